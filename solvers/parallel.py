"""Where independent work runs: worker processes on this machine (the default), or a Ray cluster.

The main job's trials and interaction-learning chunks (:mod:`solvers.worlds`) and the baselines'
training runs are independent tasks, each seeded by what it is (a trial's seed comes from its
index, :func:`solvers.worlds.trial_seeds`), so where a task runs changes nothing in its result:
the same settings give the same figures locally and on Ray (tested on a local two-worker Ray).

:class:`Executor` makes the pool: ``multiprocessing``'s (spawned processes) locally, or
``ray.util.multiprocessing.Pool`` (Ray actors: the same ``map``/``imap_unordered``/initializer
API) when ``ray=True``.  With Ray and no address, a Ray instance is started in this process for
the run (``num_cpus=workers``) and stopped after it, unless one is already running here;
``ray_address`` (or the ``RAY_ADDRESS`` environment variable) connects to a running cluster
instead, e.g. ``"auto"`` on a node of the cluster or ``"ray://HEAD:10001"`` from outside it.  A
cluster's nodes must be able to import BallSort: install it on every node, or let the executor
ship the two packages with the job (``ship_code=True``, the default for a remote address:
Ray's ``runtime_env={"py_modules": [...]}``).

    from solvers.parallel import Executor
    with Executor(workers=2, ray=True).pool(2) as pool:
        print(sorted(pool.imap_unordered(abs, [-2, -1, 3])))   # [1, 2, 3]
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["Executor", "check_ray_flags", "worker_cached"]


@dataclasses.dataclass(frozen=True)
class Executor:
    """Where a batch of independent tasks runs (module docstring).

    Args:
        workers: processes (local) or Ray actors (0: this machine's ``os.cpu_count()``; on a
            cluster, give the number of actors to start).
        ray: run the tasks on Ray (needs ``pip install ray``: the ``cluster`` extra).
        ray_address: the cluster to connect to (``None``: ``RAY_ADDRESS`` if set, else a Ray
            started here for the run).
        ship_code: send the ``sortenv`` and ``solvers`` packages to the cluster with the job
            (``None``: when connecting to an address).
    """

    workers: int = 0
    ray: bool = False
    ray_address: str | None = None
    ship_code: bool | None = None

    def __post_init__(self):
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 0:
            raise ValueError(f"workers={self.workers!r} is invalid: expected a whole number >= 0 (0: every core)")
        if self.ray_address is not None and not self.ray:
            raise ValueError(f"ray_address={self.ray_address!r} is given without ray=True: ask for Ray too "
                             "(--ray --ray-address ADDRESS)")
        if self.ray_address is not None and (not isinstance(self.ray_address, str) or not self.ray_address.strip()):
            raise ValueError(f"ray_address={self.ray_address!r} is invalid: expected an address such as 'auto' or "
                             "'ray://HEAD:10001'")

    @classmethod
    def from_flags(cls, *, workers: int, ray: bool, ray_address: str = "") -> Executor:
        """The executor of a command line's ``--workers``, ``--ray`` and ``--ray-address`` (``""``: none)."""
        return cls(workers=workers, ray=ray, ray_address=ray_address or None)

    @property
    def address(self) -> str | None:
        """The cluster to connect to, or ``None`` for a Ray started here."""
        return self.ray_address or os.environ.get("RAY_ADDRESS") or None

    def n_workers(self, tasks: int | None = None) -> int:
        """Workers for ``tasks`` tasks (never more workers than tasks, at least one)."""
        n = self.workers or os.cpu_count() or 1
        return max(1, min(n, tasks)) if tasks is not None else n

    @contextlib.contextmanager
    def pool(self, processes: int, initializer: Callable | None = None, initargs: tuple = ()) -> Iterator[Any]:
        """A pool of ``processes`` workers with the ``multiprocessing.Pool`` API, each running
        ``initializer(*initargs)`` once; closed (and a Ray started for it stopped) on exit."""
        if not self.ray:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(processes, initializer=initializer, initargs=initargs) as pool:
                yield pool
            return
        with _ray_session(self, processes):
            from ray.util.multiprocessing import Pool

            pool = Pool(processes, initializer=initializer, initargs=initargs)
            try:
                yield _RaisingPool(pool)
            finally:
                pool.terminate()

    def session(self):
        """A context in which Ray stays up (started here or connected) for every pool made inside it,
        instead of one start per pool; a no-op locally."""
        return _ray_session(self, self.n_workers()) if self.ray else contextlib.nullcontext()

    def describe(self) -> str:
        """One line for a log: where the tasks run."""
        if not self.ray:
            return f"local processes ({self.n_workers()})"
        return f"Ray at {self.address}" if self.address else f"a local Ray ({self.n_workers()} workers)"


def check_ray_flags(ray: bool, ray_address: str) -> None:
    """A command line's ``--ray-address`` needs ``--ray`` (a settings dataclass checks it when parsed)."""
    if ray_address and not ray:
        raise ValueError(f"--ray-address={ray_address!r} is given without --ray: add --ray to run on Ray")


_CACHE: dict = {}


def worker_cached(key, make: Callable[[], Any]) -> Any:
    """``make()``'s result, made once per worker process and key: what a task needs that is costly to
    build (models, agents) is built by the first task of a worker that needs it and kept for the
    others.  A task function defined in a script run as ``__main__`` is sent to Ray workers by value,
    with its own copy of the script's globals, so a pool initializer cannot leave state in them for
    the tasks; this cache lives in the library, which every worker imports."""
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


class _RaisingPool:
    """Ray's pool with ``multiprocessing``'s failure semantics: a task's exception is raised where
    its result is read (Ray's ``imap_unordered`` yields the error as a result instead)."""

    def __init__(self, pool):
        self._pool = pool

    def map(self, fn, items) -> list:
        return [_result(r) for r in self._pool.map(fn, items)]

    def imap_unordered(self, fn, items):
        for r in self._pool.imap_unordered(fn, items):
            yield _result(r)


def _result(r):
    from ray.exceptions import RayError
    from ray.util.multiprocessing.pool import PoolTaskError

    if isinstance(r, PoolTaskError):
        raise r.underlying
    if isinstance(r, RayError):  # a worker that failed (a task's own exception comes as its cause's type)
        raise r
    return r


def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise ImportError("ray=True needs Ray: pip install 'ballsort[cluster]' (or pip install ray)") from e
    return ray


@contextlib.contextmanager
def _ray_session(ex: Executor, processes: int):
    """Ray initialised for the pool: connected to ``ex.address`` or started here; stopped after
    only if it was started here."""
    ray = _import_ray()
    if ray.is_initialized():
        yield
        return
    kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
    ship = ex.ship_code if ex.ship_code is not None else ex.address is not None
    if ship:
        import solvers
        import sortenv

        kwargs["runtime_env"] = {"py_modules": [sortenv, solvers]}
    if ex.address is None:
        kwargs["num_cpus"] = max(processes, ex.workers or 0)
    ray.init(address=ex.address, **kwargs)
    try:
        yield
    finally:
        ray.shutdown()
