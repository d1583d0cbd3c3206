"""Episodes spread over Ray workers: ``coopmanip eval``, ``record`` and the soak with ``--ray``.

A job (what to build: the task, its fidelity and time limit, the operator) is sent once to each
of ``workers`` Ray actors; each builds its env and operator once and then runs the episodes it
is given, one reset seed at a time. An episode depends only on its seed (the env is reset with
it, and an operator that draws random numbers is reseeded from it: :func:`reseed`), so the
results are the same as a single-process run's for the same seeds, whichever worker ran
which episode; they come back in seed order.

Where Ray runs:

- ``--ray`` alone: ``ray.init()``, which joins the cluster that ``RAY_ADDRESS`` names, or else
  starts a local Ray instance with this machine's CPUs;
- ``--ray ADDRESS``: that cluster (``ray://host:10001`` for a Ray client, ``host:6379`` or
  ``auto`` from a node of it).

A model file (an SB3 zip or a BC model folder) is read here and sent to the workers with the
job, so a cluster's nodes need coopmanip installed but not the file. Every worker runs
single-threaded BLAS (``OPENBLAS_NUM_THREADS=1``), one CPU each.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from coopmanip.errors import ConfigError
from coopmanip.validate import positive_int

#: the environment every Ray worker runs with
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def import_ray() -> Any:
    """The ``ray`` module, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install 'coopmanip[ray]' (or pip install ray)"
                          ) from None
    return ray


def connect(address: str | None = None, num_cpus: int | None = None) -> Any:
    """Ray, initialised: ``address`` (``None``: ``RAY_ADDRESS`` or a local instance of
    ``num_cpus`` CPUs, default all) once per process; returns the ``ray`` module."""
    ray = import_ray()
    if not ray.is_initialized():
        kw: dict[str, Any] = {"runtime_env": {"env_vars": dict(WORKER_ENV)},
                              "include_dashboard": False, "log_to_driver": True,
                              "configure_logging": False}
        if address:
            kw["address"] = address
        elif num_cpus is not None and not os.environ.get("RAY_ADDRESS"):
            kw["num_cpus"] = int(num_cpus)
        try:
            ray.init(**kw)
        except ConnectionError as exc:
            raise ConfigError(f"could not reach the Ray cluster at {address or 'RAY_ADDRESS'}"
                              f": {exc}") from None
    return ray


def ray_option(value: str | None) -> bool | str:
    """``--ray``'s value as :func:`evaluate` and ``record`` take it."""
    if value is None:
        return False
    return value or True


def add_ray_options(p: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]`` and ``--workers N`` on a sub-command that runs episodes."""
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="spread the episodes over Ray workers (extra ray): alone, the cluster "
                        "RAY_ADDRESS names or a local Ray instance; or a cluster's address. "
                        "The results are those of a run without it")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="with --ray: how many workers (default: the cluster's CPUs)")


def reseed(operator: Any, seed: int) -> None:
    """Reseed an operator's random draws from an episode's reset seed, if it draws any (its
    ``reseed(seed)``), so that an episode depends on its seed alone."""
    f = getattr(operator, "reseed", None)
    if callable(f):
        f(int(seed))


def pack_operator(operator: str | Path) -> Any:
    """An operator as a job carries it: a baseline's name, or a model file's or folder's
    bytes (read here, so that the workers need not see the file)."""
    p = Path(operator)
    if str(operator) in ("scripted", "random", "linear") or not p.exists():
        return str(operator)
    if p.is_dir():
        files = {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*"))
                 if f.is_file()}
        return {"dir": p.name, "files": files}
    return {"file": p.name, "bytes": p.read_bytes()}


def unpack_operator(packed: Any, where: Path) -> str:
    """The operator name or model path a worker builds from :func:`pack_operator`'s value."""
    if isinstance(packed, str):
        return packed
    if "dir" in packed:
        root = where / packed["dir"]
        for rel, data in packed["files"].items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_bytes(data)
        return str(root)
    path = where / packed["file"]
    path.write_bytes(packed["bytes"])
    return str(path)


class EpisodeWorker:
    """Runs a job's episodes (a Ray actor: :func:`run_episodes_on_ray` makes them).

    Args:
        job: ``{"kind": "eval" | "record", ...}``: the task, ``scene``, ``base_fidelity``,
            ``max_episode_steps``, ``operator`` (:func:`pack_operator`), ``seed`` (the
            operator's) and ``deterministic``.
    """

    def __init__(self, job: dict[str, Any]) -> None:
        self.job = job
        self._tmp = tempfile.TemporaryDirectory(prefix="coopmanip-worker-")
        which = unpack_operator(job["operator"], Path(self._tmp.name))
        from coopmanip.learning.rl import make_operator

        if job["kind"] == "eval":
            from coopmanip.learning.rl import make_env

            self.env = make_env(job["task"], job["base_fidelity"], job["max_episode_steps"],
                                scene=job.get("scene", "paper-real"))
        elif job["kind"] == "record":
            from coopmanip.envs.session import Session

            self.env = Session(scene=job["scene"], task=job["task"],
                               base_fidelity=job["base_fidelity"], seed=int(job["seed"]),
                               max_episode_steps=job["max_episode_steps"]).make_env(wrap=True)
        else:
            raise ConfigError(f"unknown job kind {job['kind']!r}; valid: eval, record")
        self.op = make_operator(which, self.env, seed=int(job["seed"]),
                                deterministic=bool(job["deterministic"]))

    def run(self, seed: int) -> Any:
        """One episode from reset seed ``seed``: an
        :class:`~coopmanip.learning.rl.EpisodeRecord` (eval) or the recorded episode (record).
        """
        if self.job["kind"] == "eval":
            from coopmanip.learning.rl import run_episodes

            return run_episodes(self.env, self.op, 1, seed=seed).episodes[0]
        from coopmanip.learning.datasets import _run_episodes

        return _run_episodes(self.env, self.op, 1, seed, None)[0]

    def pid(self) -> int:
        return os.getpid()


def run_episodes_on_ray(job: dict[str, Any], seeds: Sequence[int], workers: int | None = None,
                        address: str | None = None,
                        progress: Callable[[int, Any], None] | None = None) -> list[Any]:
    """Run one episode per seed of ``seeds`` over ``workers`` Ray actors (default: the
    cluster's CPUs, at most one per episode); the results in the order of ``seeds``.
    ``progress(index, result)`` is called as each comes back, in order."""
    ray = connect(address)
    if workers is None:
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    n = max(1, min(workers, len(seeds)))
    actor = ray.remote(num_cpus=1)(EpisodeWorker)
    pool = [actor.remote(job) for _ in range(n)]
    try:
        from ray.util import ActorPool

        out = []
        results = ActorPool(pool).map(lambda a, s: a.run.remote(int(s)), list(seeds))
        for k, res in enumerate(results):
            out.append(res)
            if progress is not None:
                progress(k, res)
        return out
    except ray.exceptions.RayTaskError as exc:
        cause = exc.as_instanceof_cause()
        if isinstance(cause, ConfigError):
            raise ConfigError(str(cause).split("\n")[-1] or str(cause)) from None
        raise
    finally:
        for a in pool:
            ray.kill(a)


__all__ = ["WORKER_ENV", "EpisodeWorker", "add_ray_options", "connect", "import_ray",
           "pack_operator", "ray_option", "reseed", "run_episodes_on_ray", "unpack_operator"]
