"""Where attempts run: in this process, in a pool of worker processes, or as Ray tasks.

Every executor runs :func:`autobiopsy.compare.attempt.run_attempt` on plain-data specs and
calls ``done(outcome)`` in this process as each attempt ends (in the order they end), so the
caller can show progress; the summary never depends on that order.

- :func:`run_local` with ``workers == 1`` runs the attempts one after the other here;
  with more, in a :class:`concurrent.futures.ProcessPoolExecutor` of fresh (``spawn``)
  processes, each with its own PyBullet instance.
- :func:`run_ray` submits each attempt as a Ray task (one CPU each) to the cluster at
  ``address``, or to a local Ray started for the command. The task runs into a temporary
  folder on its node and returns the run folder packed (tar, gzip); this process unpacks it
  into the attempt's folder, so the cluster's nodes need no shared file system.
"""

from __future__ import annotations

import io
import os
import shutil
import tarfile
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from autobiopsy.compare.attempt import run_attempt, write_outcome
from autobiopsy.compare.plan import AttemptSpec
from autobiopsy.errors import ConfigError

Done = Callable[[dict[str, Any]], None]


def run_local(specs: Sequence[AttemptSpec], workers: int, done: Done) -> None:
    """Run ``specs`` here (``workers == 1``) or in ``workers`` spawned processes."""
    if workers < 1:
        raise ConfigError([f"--workers: must be at least 1 (got {workers})"])
    if workers == 1 or len(specs) <= 1:
        for spec in specs:
            done(run_attempt(spec.as_json()))
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(specs)), mp_context=ctx) as pool:
        futures = {pool.submit(run_attempt, s.as_json()): s for s in specs}
        remaining = set(futures)
        try:
            while remaining:
                finished, remaining = wait(remaining, return_when=FIRST_COMPLETED)
                for fut in finished:
                    exc = fut.exception()
                    if exc is None:
                        done(fut.result())
                    else:  # the worker died (killed, out of memory)
                        done(_crashed(futures[fut], exc,
                                      persist=not isinstance(exc, BrokenProcessPool)))
        except BaseException:
            # Stop now, not after the attempts already handed to the workers: queued ones are
            # cancelled and the running ones get SIGTERM, which the engine turns into a safe
            # stop (an interrupted attempt writes no outcome and is redone next time).
            procs = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
            raise


def _crashed(spec: AttemptSpec, exc: BaseException, persist: bool = True) -> dict[str, Any]:
    """The outcome of an attempt whose process died: written to its folder (a counted
    failure), or, when ``persist`` is false (the pool broke, so the attempt may never have
    started), left pending for the next ``compare`` and reported ``not_run``."""
    outcome = {**spec.as_json(), "status": "error" if persist else "not_run",
               "failed_step": None, "error_type": type(exc).__name__,
               "error": str(exc) or repr(exc), "wall_s": 0.0, "host": "", "pid": 0}
    if persist:
        write_outcome(Path(spec.run_dir), outcome)
    return outcome


# --- Ray ----------------------------------------------------------------------------------
def packed_attempt(spec_json: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """Run one attempt into a temporary folder and return its outcome and the folder as a
    gzipped tar (the body of a Ray task)."""
    with tempfile.TemporaryDirectory(prefix="autobiopsy-attempt-") as tmp:
        local = Path(tmp) / "run"
        outcome = run_attempt({**spec_json, "run_dir": str(local)})
        buf = io.BytesIO()
        if local.exists():
            with tarfile.open(fileobj=buf, mode="w:gz") as tar:
                for entry in sorted(local.iterdir()):
                    if entry.name != ".lock":
                        tar.add(entry, arcname=entry.name)
        return {**outcome, "run_dir": spec_json["run_dir"]}, buf.getvalue()


def unpack_attempt(spec: AttemptSpec, outcome: dict[str, Any], packed: bytes) -> None:
    """Put a Ray task's run folder in place of the attempt's folder (unpacked beside it, then
    renamed, so the folder is either the old one or the whole new one)."""
    target = Path(spec.run_dir)
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.parent))
    try:
        if packed:
            with tarfile.open(fileobj=io.BytesIO(packed), mode="r:gz") as tar:
                tar.extractall(staging, filter="data")
        if outcome.get("status") != "interrupted":
            write_outcome(staging, outcome)
        if target.exists():
            shutil.rmtree(target)
        os.replace(staging, target)
    finally:
        if staging.exists():
            shutil.rmtree(staging)


def check_address(address: str | None) -> None:
    """Refuse an ``--address`` that is not ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``.

    Raises:
        ConfigError: one line naming ``--address``.
    """
    if address is None or address == "auto":
        return
    rest = address.removeprefix("ray://")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError([f"--address {address}: expected auto, HOST:PORT or "
                           "ray://HOST:PORT of a Ray cluster's head"])


def probe_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a ``HOST:PORT`` where nothing accepts a TCP connection within ``timeout_s``
    (Ray itself retries for a minute or more before it gives up).

    Raises:
        ConfigError: one line naming ``--address``.
    """
    import socket

    if address == "auto":
        return
    host, _, port = address.removeprefix("ray://").rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ConfigError([f"--address {address}: no Ray cluster answers there "
                           f"({exc.strerror or exc})"]) from None


def run_ray(specs: Sequence[AttemptSpec], address: str | None, done: Done,
            num_cpus: int | None = None) -> None:
    """Run ``specs`` as Ray tasks (one CPU each).

    Args:
        specs: the attempts.
        address: a running cluster's head (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``);
            None starts a local Ray for this call (``num_cpus`` CPUs, default all) and stops
            it afterwards.
        done: called with each outcome as it arrives.
        num_cpus: CPUs of the local Ray (ignored with ``address``).

    Raises:
        ConfigError: Ray is not installed (the ``ray`` extra), the address is malformed, or
            no cluster answers there.
    """
    check_address(address)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise ConfigError(["--executor ray: Ray is not installed; pip install "
                           "'autobiopsy[ray]'"]) from None
    if address is not None:
        probe_address(address)
    started = False
    if not ray.is_initialized():
        try:
            if address is None:
                ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            else:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ConfigError([f"--address {address}: cannot connect to a Ray cluster: "
                               f"{first}"]) from None
        started = True
    try:
        task = ray.remote(num_cpus=1)(packed_attempt)
        refs = {task.remote(s.as_json()): s for s in specs}
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                spec = refs[ref]
                try:
                    outcome, packed = ray.get(ref)
                except Exception as exc:
                    done(_crashed(spec, exc))
                    continue
                unpack_attempt(spec, outcome, packed)
                done(outcome)
    finally:
        if started:
            ray.shutdown()
