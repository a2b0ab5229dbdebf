"""Episodes as Ray tasks: the evaluation harness past one machine.

``evaluate(..., backend="ray")`` (and ``deform eval ... --ray [ADDRESS]``) runs each episode
as one Ray task instead of in a local process pool; everything else (rows, the rows file,
``--resume``, the progress bar) is the same, and so are the rows: an episode depends only on
its (policy, scenario, seed, N), not on where it ran (the timing fields ``policy_ms_mean`` and
``policy_ms_p95`` are measurements and differ from run to run on any backend).

=====================  ==========================================================================
address                what :func:`init` does
=====================  ==========================================================================
None                   start a local Ray on this machine (``num_cpus``: all cores by default)
``"auto"``             join the cluster this machine belongs to (``ray start --head`` / ``--address``)
``"ray://HOST:10001"`` connect to a remote cluster through Ray Client
=====================  ==========================================================================

A task whose worker process dies (killed, out of memory, its node lost) is retried up to
``retries`` times by Ray; if it still does not return, its episode comes back as a
:class:`~deform_env.parallel.WorkerLost` (a failed row with ``error = "WorkerLost: ..."``),
never silently dropped, and ``--resume`` runs it again.  An exception inside an episode is
already a failed row (:func:`~deform_lab.evaluation.run_episode_row`).

Each task asks for one CPU: the expert is single-threaded per episode, so a node runs as many
episodes at once as it has cores.  Workers run with one BLAS/OpenMP thread
(``OMP_NUM_THREADS=1`` and friends), as the local pool does.

Ray is an optional dependency (``pip install "deform-env[ray]"``); nothing else in the
package imports it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from deform_env.parallel import WorkerLost

__all__ = ["init", "iter_ray", "ray_map", "RETRIES"]

#: how many times Ray runs a task again after its worker process died
RETRIES = 2

#: environment of every worker: one thread per numerical library, headless rendering
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}


def _ray():
    try:
        import ray
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError('the Ray backend needs Ray: pip install "deform-env[ray]" (or: pip install "ray>=2.40,<3")') from None
    return ray


def init(address: str | None = None, num_cpus: int | None = None) -> None:
    """Start or join Ray unless this process already has (see the module docstring's table).

    Args:
        address: None (a local Ray), ``"auto"`` or a ``ray://`` address.
        num_cpus: CPUs of a local Ray (None: all cores); ignored when joining a cluster.
    """
    ray = _ray()
    if ray.is_initialized():
        return
    env = dict(_WORKER_ENV)
    if os.environ.get("PYTHONPATH"):  # a user's own policy modules (``module:factory``) stay importable
        env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    ray.init(
        address=address,
        num_cpus=num_cpus if address is None else None,
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": env},
    )


def iter_ray(
    fn: Callable[[Any], Any],
    jobs: Iterable[Any],
    address: str | None = None,
    num_cpus: int | None = None,
    progress: bool = False,
    desc: str = "episodes",
    retries: int = RETRIES,
) -> Iterator[tuple[Any, Any]]:
    """Yield ``(job, fn(job))`` as each Ray task finishes (the contract of
    :func:`deform_env.parallel.iter_parallel`): one task per job, one CPU each.

    ``fn`` must be importable by the workers (a module-level function).  A job whose worker
    died ``retries + 1`` times yields a :class:`~deform_env.parallel.WorkerLost`; an exception
    raised by ``fn`` itself is raised here.  Ctrl-C cancels every task not finished.
    """
    ray = _ray()
    init(address, num_cpus)
    remote = ray.remote(num_cpus=1, max_retries=int(retries), retry_exceptions=False)(fn)
    jobs = list(jobs)
    refs = {remote.remote(j): j for j in jobs}
    pending = list(refs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=f"{desc} (ray)", mininterval=0.5)
    lost = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError, ray.exceptions.OutOfMemoryError, ray.exceptions.ObjectLostError)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            ref = done[0]
            try:
                r = ray.get(ref)
            except lost as e:
                r = WorkerLost(f"ray worker lost after {retries} retries: {type(e).__name__}: {str(e).splitlines()[0][:200]}")
            if bar:
                bar.update()
            yield refs[ref], r
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if bar:
            bar.close()


def ray_map(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int | None = None, address: str | None = None) -> list[Any]:
    """``[fn(j) for j in jobs]`` as Ray tasks, in job order: the ``mapper`` that
    :mod:`deform_train.imitation` takes for expert demonstrations and DAgger's labelled learner
    episodes (``workers``: the CPUs of a local Ray).

    Raises:
        WorkerLost: a job's worker died on every try.
    """
    jobs = list(jobs)
    out: dict[int, Any] = {}
    for (k, _), r in iter_ray(_indexed, list(enumerate((fn, j) for j in jobs)), address=address, num_cpus=workers):
        if isinstance(r, WorkerLost):
            raise r
        out[k] = r[1]
    return [out[k] for k in range(len(jobs))]


def _indexed(item: tuple[int, tuple[Callable[[Any], Any], Any]]) -> tuple[int, Any]:
    k, (fn, job) = item
    return k, fn(job)
