"""Run sweep cells as Ray tasks: ``airec sweep ... --executor ray [--ray-address ADDR]``.

Each chunk of a cell is one Ray task (one worker process) calling
:func:`airec_jax.play.runner.run_cell`, so its episodes are still played as one batch inside
the task; Ray spreads the chunks over the cores or machines of a cluster, several chunks
of one cell when the sweep has fewer unfinished cells than the cluster has slots
(:meth:`RayExecutor.slots`). Finished chunks come back in any order; :func:`airec_jax.experiments.sweep.run_sweep` writes them (lock, resume,
progress bar and atomic cell files are unchanged).

Ray is an optional extra (``pip install 'airec-jax[ray]'``) and is imported only when a
:class:`RayExecutor` is made. On a remote cluster every node needs ``airec-jax``
installed (or pass ``runtime_env``).
"""
from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import warnings
from typing import Iterable, Optional

from airec_jax.config import ConfigError

INSTALL_HINT = "Ray is not installed; pip install 'airec-jax[ray]' to use --executor ray"
_DEVICE_FLAG = re.compile(r"--xla_force_host_platform_device_count=\S+")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(INSTALL_HINT) from None
    return ray


def run_cell_task(run_kwargs: dict, cpu_devices: int) -> dict:
    """The body of one Ray task (a module-level function, so workers import it by name).

    Before JAX starts its backends in this worker, expose as many CPU devices as the task
    reserved cores (``AIREC_CPU_DEVICES`` still wins), not one per core of the machine:
    cells share the machine. Results do not depend on the device count."""
    if "AIREC_CPU_DEVICES" not in os.environ:
        flags = _DEVICE_FLAG.sub("", os.environ.get("XLA_FLAGS", "")).strip()
        os.environ["XLA_FLAGS"] = flags
        os.environ["AIREC_CPU_DEVICES"] = str(cpu_devices)
    # A terminal's Ctrl-C reaches the whole process group; the driver stops the tasks
    # itself (cancel, shutdown), so a worker must not die of it first.
    with contextlib.suppress(ValueError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    from airec_jax.play import runner
    runner.use_all_cpu_cores()          # no-op once this worker's backends have started
    runner.enable_compilation_cache()
    return runner.run_cell(**run_kwargs)


_WATCHDOG_SRC = r'''
import os
import signal
import time


def _ray_descendants(root: int) -> dict:
    """{pid: start time} of the Ray processes below ``root`` (from /proc; Linux)."""
    children = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
            children.setdefault(int(fields[1]), []).append((int(entry), int(fields[19])))
        except (OSError, IndexError, ValueError):
            continue
    found, todo = {}, [root]
    while todo:
        for pid, start in children.get(todo.pop(), ()):
            todo.append(pid)
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    cmd = f.read()
            except OSError:
                continue
            if b"ray" in cmd:
                found[pid] = start
    return found


def _reap(pids: dict) -> None:
    """SIGKILL each recorded process still alive with the same start time."""
    for pid, start in pids.items():
        try:
            with open(f"/proc/{pid}/stat", "rb") as f:
                if int(f.read().rsplit(b")", 1)[1].split()[19]) != start:
                    continue
            os.kill(pid, signal.SIGKILL)
        except (OSError, IndexError, ValueError):
            continue


def _watchdog(parent: int) -> None:
    """A process of its own session that keeps the list of the sweep's local Ray
    processes and kills them once the sweep's process is gone (even by SIGKILL: Ray's
    own fate sharing stops the raylet and GCS but leaves their agents behind) or closes
    its stdin (the sweep is over)."""
    import select
    import sys
    seen, me = {}, os.getpid()
    while os.getppid() == parent:
        seen.update(_ray_descendants(parent))
        seen.pop(me, None)                  # its own command line names ray_executor
        ready, _, _ = select.select([sys.stdin], [], [], 1.0)
        if ready and not sys.stdin.buffer.read1(64):
            break
    time.sleep(1.0)          # let a normal ray.shutdown finish first
    _reap(seen)
'''
# Standalone source (run with ``python -c``, no airec_jax import: the package imports jax,
# which takes seconds); the same functions are defined here for the executor's use.
exec(_WATCHDOG_SRC)


class RayExecutor:
    """Sweep executor: ``run_sweep(cells, out, executor=RayExecutor())``.

    address: None starts (or attaches to, e.g. through ``RAY_ADDRESS``) a local instance
    with ``ray.init()``; otherwise a cluster address such as ``"auto"`` or
    ``"ray://host:10001"``. If Ray is already initialised in this process it is used as
    is. num_cpus_per_task: cores each cell reserves (default 1: a cell is one process).
    runtime_env: passed to ``ray.init`` when this executor connects.

    Only a connection this executor opened is closed (``ray.shutdown()``) after the sweep;
    for a cluster that just disconnects this driver.
    """

    def __init__(self, address: Optional[str] = None, num_cpus_per_task: float = 1,
                 runtime_env: Optional[dict] = None):
        if isinstance(num_cpus_per_task, bool) or \
                not isinstance(num_cpus_per_task, (int, float)) or not num_cpus_per_task > 0:
            raise ConfigError(f"num_cpus_per_task must be a positive number, "
                              f"got {num_cpus_per_task!r}")
        if address is not None and (not isinstance(address, str) or not address.strip()):
            raise ConfigError(f"ray address must be a non-empty string such as 'auto' or "
                              f"'ray://host:10001', got {address!r}")
        self.ray = _import_ray()
        self.address = address
        self.num_cpus_per_task = num_cpus_per_task
        self.runtime_env = runtime_env

    def _connect(self) -> bool:
        """Initialise Ray if needed; True when this call opened the connection."""
        ray = self.ray
        if ray.is_initialized():
            return False
        kwargs = {"include_dashboard": False} if self.address is None else {}
        if self.runtime_env is not None:
            kwargs["runtime_env"] = self.runtime_env
        try:
            with warnings.catch_warnings():
                # ray.init spawns its processes with fork+exec (safe), which JAX warns
                # about once its backends are up in this driver
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                        category=RuntimeWarning)
                ray.init(address=self.address, **kwargs)
        except Exception as e:  # noqa: BLE001 - one line instead of a traceback
            where = "a local Ray instance" if self.address is None \
                else f"Ray at {self.address!r}"
            msg = " ".join(str(e).split()) or type(e).__name__
            raise ConfigError(f"cannot start or reach {where}: {msg}") from None
        self._start_watchdog()
        return True

    def _start_watchdog(self):
        """For a local instance: no Ray process may outlive the sweep (see _watchdog)."""
        self._watch = None
        if self.address is not None or not os.path.isdir("/proc"):
            return
        code = f"{_WATCHDOG_SRC}\n_watchdog({os.getpid()})"
        try:
            self._watch = subprocess.Popen([sys.executable, "-c", code],
                                           stdin=subprocess.PIPE, start_new_session=True)
        except OSError:
            self._watch = None

    def _stop_watchdog(self):
        watch = getattr(self, "_watch", None)
        if watch is not None:
            with contextlib.suppress(OSError):
                watch.stdin.close()
            with contextlib.suppress(subprocess.TimeoutExpired):
                watch.wait(timeout=10)

    @staticmethod
    def _unwrap(err: BaseException) -> BaseException:
        """The cell's own exception (e.g. ConfigError) rather than Ray's wrapper."""
        cause = getattr(err, "cause", None)
        return cause if isinstance(cause, Exception) else err

    @contextlib.contextmanager
    def _interrupts(self):
        """While tasks run, SIGINT and SIGTERM only set a flag, which the wait loop turns
        into KeyboardInterrupt between two Ray calls (a KeyboardInterrupt inside Ray's
        own calls could crash it); a second SIGINT interrupts at once."""
        self._stop = False
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum, frame):
            if self._stop and signum == signal.SIGINT:
                raise KeyboardInterrupt
            self._stop = True

        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    @contextlib.contextmanager
    def session(self):
        """One connection for a whole sweep: ``run_sweep`` plays its rounds of chunks
        inside it, so a local Ray instance starts once, not once per round; it is
        stopped (or a cluster disconnected) when the session ends, if this executor
        opened it."""
        opened = self._connect()
        self._in_session = True
        try:
            yield self
        finally:
            self._in_session = False
            if opened:
                try:
                    self.ray.shutdown()
                finally:
                    self._stop_watchdog()

    def slots(self) -> int:
        """Chunks this executor plays at once: the cluster's CPUs over
        ``num_cpus_per_task`` (at least 1). With fewer unfinished cells than that, a
        round of the sweep gives a cell several consecutive chunks
        (:mod:`airec_jax.experiments.sweep_parts`), so one long cell uses every core.
        1 until Ray is initialised (``run_sweep`` asks inside the executor's session)."""
        if not self.ray.is_initialized():
            return 1
        cpus = float(self.ray.cluster_resources().get("CPU", 1))
        return max(1, int(cpus // self.num_cpus_per_task))

    def imap(self, cells: Iterable) -> Iterable:
        """Submit every cell, then yield ``(cell, summary)`` as each task finishes; a task
        that raised yields its exception instead of a summary. Ctrl-C (or SIGTERM) stops
        the tasks and, for a local instance this executor started, Ray itself, then
        raises KeyboardInterrupt (the sweep's one-line message and resume)."""
        ray = self.ray
        cells = list(cells)
        opened = self._connect() and not getattr(self, "_in_session", False)
        refs = {}
        with self._interrupts():
            yield from self._run(ray, cells, refs, opened)
            if self._stop:      # a stop that came while the last result was written
                raise KeyboardInterrupt

    def _run(self, ray, cells, refs, opened):
        try:
            task = ray.remote(run_cell_task).options(
                num_cpus=self.num_cpus_per_task, max_retries=0)
            devices = max(1, int(self.num_cpus_per_task))
            for c in cells:
                refs[task.remote(c.run_kwargs(), devices)] = c
            while refs:
                if self._stop:
                    raise KeyboardInterrupt
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
                for ref in ready:
                    cell = refs.pop(ref)
                    try:
                        summary = ray.get(ref)
                    except (KeyboardInterrupt, SystemExit):
                        raise
                    except Exception as e:  # noqa: BLE001 - reported, the sweep goes on
                        summary = self._unwrap(e)
                    yield cell, summary
        finally:
            for ref in refs:            # interrupted or abandoned: stop what is left
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001
                    pass
            if opened:
                try:
                    ray.shutdown()
                finally:
                    self._stop_watchdog()
