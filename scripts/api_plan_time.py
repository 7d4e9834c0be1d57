"""CPU seconds per ``Planner.plan`` call (the Python API), on one or two checkouts.

  python3 scripts/api_plan_time.py [CHECKOUT ...] [--domain maintenance --setting medium
      --sims 8192 --repeats 3]

Each checkout (default: this one) runs in its own process (one JAX CPU device): it plans
once from the initial belief to compile, then ``--repeats`` times with other seeds, and
prints the CPU seconds per plan and the last plan's action and Q-values, so two checkouts
can be compared for speed and checked for equal plans in one command. Found this way: with
a batch of one tree the lane search copied the tree's child visit counts every lane
iteration (results/bench/api_plan_batch_of_two_a73a544.txt: searching two trees hid it);
the copy itself is gone since the lone lane gathers its row as two
(results/bench/api_plan_one_tree_cb11163.txt).
"""
import argparse
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHILD = r"""
import sys, time
sys.path.insert(0, sys.argv[1])
import airec_jax
from airec_jax import Planner
domain, setting, sims, repeats = sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
p = Planner(domain, setting=setting or None, sims=sims)
b = p.initial_belief(seed=0)
plan = p.plan(b, seed=1)
t = time.process_time()
for s in range(repeats):
    plan = p.plan(b, seed=2 + s)
cpu = (time.process_time() - t) / repeats
print(f"{sys.argv[1]}: {cpu:.4f} CPU s per plan; action {plan.action}, Q "
      + " ".join(f"{float(q):.4f}" for q in plan.q_values))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkouts", nargs="*", default=[ROOT])
    ap.add_argument("--domain", default="maintenance")
    ap.add_argument("--setting", default="medium")
    ap.add_argument("--sims", type=int, default=8192)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    env = dict(os.environ, AIREC_CPU_DEVICES="1")
    for c in args.checkouts:
        proc = subprocess.run([sys.executable, "-c", CHILD, os.path.abspath(c), args.domain,
                               args.setting, str(args.sims), str(args.repeats)],
                              capture_output=True, text=True, env=env)
        if proc.returncode:
            sys.exit(f"{c}: failed: {proc.stderr.strip().splitlines()[-1:]}")
        print(proc.stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
