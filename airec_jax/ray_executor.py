"""Run sweep cells as Ray tasks: ``airec sweep ... --executor ray [--ray-address ADDR]``.

Each cell is one Ray task (one worker process) calling
:func:`airec_jax.runner.run_cell`, so its episodes are still played as one batch inside
the task; Ray only spreads whole cells over the cores or machines of a cluster. Finished
cells come back in any order; :func:`airec_jax.sweep.run_sweep` writes them (lock, resume,
progress bar and atomic cell files are unchanged).

Ray is an optional extra (``pip install 'airec-jax[ray]'``) and is imported only when a
:class:`RayExecutor` is made. On a remote cluster every node needs ``airec-jax``
installed (or pass ``runtime_env``).
"""
from __future__ import annotations

import os
import re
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
    from airec_jax import runner
    runner.use_all_cpu_cores()          # no-op once this worker's backends have started
    runner.enable_compilation_cache()
    return runner.run_cell(**run_kwargs)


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
        return True

    @staticmethod
    def _unwrap(err: BaseException) -> BaseException:
        """The cell's own exception (e.g. ConfigError) rather than Ray's wrapper."""
        cause = getattr(err, "cause", None)
        return cause if isinstance(cause, Exception) else err

    def imap(self, cells: Iterable) -> Iterable:
        """Submit every cell, then yield ``(cell, summary)`` as each task finishes; a task
        that raised yields its exception instead of a summary."""
        ray = self.ray
        cells = list(cells)
        opened = self._connect()
        refs = {}
        try:
            task = ray.remote(run_cell_task).options(
                num_cpus=self.num_cpus_per_task, max_retries=0)
            devices = max(1, int(self.num_cpus_per_task))
            for c in cells:
                refs[task.remote(c.run_kwargs(), devices)] = c
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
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
                ray.shutdown()
