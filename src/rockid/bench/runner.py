"""Run the grid: local processes (``jobs``) or a Dask cluster (``scheduler``).

Trials are appended to ``OUT/trials.jsonl`` as they finish (one JSON object a
line, flushed line by line), so an interrupted run loses nothing finished and a
rerun of the same command skips every stored trial. Rows are matched by the
digest of everything that determines them (``grid.digest``), never by name;
rows of any shape live side by side (a case with other terms adds its own
fields). Lines that cannot be read are set aside in ``trials.rejected``; one
bench at a time writes into a folder (``out_lock``); workers die with the
bench. A progress line on stderr shows trials done, rate and ETA.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..progress import Progress
from .grid import BenchCase, Trial, Variant, base_config, make_record
from .scores import score_trial

try:
    import fcntl
except ImportError:  # not POSIX: no lock (readers still keep one row per digest)
    fcntl = None  # type: ignore[assignment]

__all__ = ["GridTask", "score_grid_task", "run_trials", "run_tasks", "crlb_table",
           "truth_cycles", "store_columns", "read_store", "store_path", "select_rows", "out_lock",
           "STORE_NAME", "code_fingerprint", "dependency_versions", "NUMERIC_DEPENDENCIES",
           "store_provenance", "DerivedCache", "unit_crlb"]


class DerivedCache:
    """What a report derives from the code alone (CRLB tables, figure inputs), kept on disk.

    Rebuilding a report from a complete store must not redo the slow parts
    (the bound's sensitivity ODEs, the response figure's simulations): they are
    kept in ``OUT/derived.json`` under the code fingerprint, so a code or
    library change discards them with the trials. The file is written only when
    its content changes, so a resumed run leaves a clone's files as they are.
    """

    def __init__(self, path: Path) -> None:
        import json

        self.path = Path(path)
        self.fingerprint = code_fingerprint()
        data: dict[str, Any] = {}
        if self.path.exists():
            try:
                data = json.loads(self.path.read_text())
            except ValueError:  # a torn write: start over
                data = {}
        if data.get("fingerprint") != self.fingerprint:
            data = {"fingerprint": self.fingerprint}
        self.data = data

    def get(self, section: str, key: str) -> Any:
        return self.data.get(section, {}).get(key)

    def set(self, section: str, key: str, value: Any) -> None:
        self.data.setdefault(section, {})[key] = value

    def save(self) -> None:
        import json

        text = json.dumps(self.data, indent=1, sort_keys=True) + "\n"
        if not self.path.exists() or self.path.read_text() != text:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(text)
            tmp.replace(self.path)  # atomic: an interrupt leaves the old file or the new one


def crlb_table(cases: list[BenchCase], variants: list[Variant],
               cache: DerivedCache | None = None) -> dict[tuple[str, str], dict[str, float]]:
    """The bound per (case, variant) and term for white noise of the variant's level.

    The bound scales with sigma, so it is computed once per record shape at
    unit sigma (and kept in ``cache``). Quantisation counts as white noise of
    step / sqrt(12); AR(1) and outlier variants get the white-noise bound of
    their sigma, as the reference the estimators are measured against.
    """
    unit: dict[tuple, dict[str, float]] = {}
    out: dict[tuple[str, str], dict[str, float]] = {}
    for case in cases:
        for var in variants:
            sigma = var.sigma if var.step == 0 else var.step / math.sqrt(12)
            if sigma <= 0:
                continue
            dt, t_end, x0, v0 = base_config(case, var)
            key = (case, dt, t_end, x0, v0)
            if key not in unit:
                unit[key] = unit_crlb(case, dt, t_end, x0, v0, cache)
            out[(case.name, var.name)] = {k: v * sigma for k, v in unit[key].items()}
    return out


def unit_crlb(case: BenchCase, dt: float, t_end: float, x0: float, v0: float,
              cache: DerivedCache | None = None) -> dict[str, float]:
    """The CRLB of each coefficient at unit white-noise sigma for one record shape."""
    ckey = repr((case.terms, case.coefficients, dt, t_end, x0, v0))
    hit = cache.get("crlb_unit_sigma", ckey) if cache is not None else None
    if hit is not None:
        return {k: float(v) for k, v in hit.items()}
    from ..uncertainty import crlb

    t = np.arange(int(round(t_end / dt)) + 1) * dt
    b = crlb(case.model, t, 1.0, x0=x0, v0=v0)
    val = {str(k): float(v) for k, v in zip(b.index, b.values)}
    if cache is not None:
        cache.set("crlb_unit_sigma", ckey, val)
    return val


def truth_cycles(cases: list[BenchCase], cache: DerivedCache | None = None
                 ) -> dict[str, dict[str, float] | None]:
    """The true model's limit cycle (amplitude, omega) per case, or None (kept in ``cache``)."""
    out = {}
    for case in cases:
        key = repr((case.terms, case.coefficients))
        hit = cache.get("limit_cycle", key) if cache is not None else None
        if hit is None:
            lc = case.model.limit_cycle()
            hit = {"cycle": None if lc is None else {"amplitude": float(lc.amplitude),
                                                     "omega": float(lc.omega)}}
            if cache is not None:
                cache.set("limit_cycle", key, hit)
        out[case.name] = hit["cycle"]
    return out


def store_columns(cases: list[BenchCase]) -> list[str]:
    """The columns every grid row has in the DataFrame ``read_store`` builds (NaN where absent)."""
    cols = ["key", "digest", "case", "variant", "sigma", "method", "seed", "failed", "failure",
            "runtime_s", "lco amplitude err%", "lco omega err%", "nrmse", "theil"]
    seen = []
    for case in cases:
        for name in case.model.names:
            if name not in seen:
                seen.append(name)
    for name in seen:
        cols += [f"coef {name}", f"se {name}", f"err% {name}", f"err/crlb {name}"]
    return cols


#: the store's file name in OUT: JSON lines, one trial per line (``store_path``)
STORE_NAME = "trials.jsonl"


def store_path(out: Path) -> Path:
    """Where a study's trials are kept in ``out``."""
    return Path(out) / STORE_NAME


def _scan_store(path: Path) -> tuple[list[dict[str, Any]], list[bytes], list[bytes]]:
    """(rows, their lines, unreadable lines) of a store; lines as bytes with their newline.

    A good line is one JSON object with a string ``key`` and ``digest`` and a boolean
    ``failed`` (every worker's row has them), ended by a newline; anything else (a
    line torn by a kill, garbage written into the file, a row of another format) is
    unreadable.
    """
    rows: list[dict[str, Any]] = []
    good: list[bytes] = []
    bad: list[bytes] = []
    if not path.exists():
        return rows, good, bad
    for line in path.read_bytes().splitlines(keepends=True):
        if not line.strip():
            continue
        row = _parse_line(line)
        if row is None:
            bad.append(line)
        else:
            rows.append(row)
            good.append(line)
    return rows, good, bad


def _parse_line(line: bytes) -> dict[str, Any] | None:
    if not line.endswith(b"\n"):
        return None  # the last line of a run killed mid-write, even when it happens to parse
    try:
        row = json.loads(line)
    except ValueError:  # not JSON, or not UTF-8 (UnicodeDecodeError is a ValueError)
        return None
    if not (isinstance(row, dict) and isinstance(row.get("key"), str)
            and isinstance(row.get("digest"), str) and isinstance(row.get("failed"), bool)):
        return None
    return row


def _set_aside_unreadable(store: Path, quiet: bool) -> None:
    """Move the store's unreadable lines to ``trials.rejected`` (appended, never overwritten).

    Run under the OUT lock, before anything is appended: the store is rewritten
    (atomically) with its good lines only, so every later line starts on a line
    of its own and every reader sees only whole rows.
    """
    _, good, bad = _scan_store(store)
    if not bad:
        return
    rejected = store.with_suffix(".rejected")
    with open(rejected, "ab") as fh:
        for line in bad:
            fh.write(line if line.endswith(b"\n") else line + b"\n")
    tmp = store.with_name(store.name + ".tmp")
    tmp.write_bytes(b"".join(good))
    tmp.replace(store)
    if not quiet:
        print(f"rockid: note: {len(bad)} unreadable line(s) of {store} (a run killed mid-write "
              f"leaves one) set aside in {rejected.name}; their trials are run again",
              file=sys.stderr)


def read_store(path: Path, columns: list[str] | None = None):
    """The store's rows as a DataFrame: one row per ``digest`` (the last one written wins).

    Rows may differ in their fields (cases with other terms, studies that added
    a column): each column is NaN where a row lacks it, and every name in
    ``columns`` is a column even when no row has it. Unreadable lines are
    skipped here (``run_tasks`` sets them aside with a note).
    """
    import pandas as pd

    df = pd.DataFrame(_scan_store(path)[0])
    if df.empty:
        return pd.DataFrame(columns=list(dict.fromkeys(["key", "digest", "failed", "failure",
                                                        *(columns or [])])))
    df = df.drop_duplicates("digest", keep="last").reset_index(drop=True)
    missing = [c for c in columns or [] if c not in df.columns]
    if missing:
        df = pd.concat([df, pd.DataFrame(np.nan, index=df.index, columns=missing)], axis=1)
    df["failed"] = df["failed"].astype(str).str.lower().isin(["true", "1"])
    df["failure"] = df["failure"].fillna("")
    return df


def select_rows(df, tasks: list[Any]):
    """The stored rows of ``tasks`` (matched by digest), in the order of their readable keys."""
    digests = {t.digest for t in tasks}
    return df[df["digest"].isin(digests)].sort_values(["key", "digest"]).reset_index(drop=True)


def _to_json(obj: Any) -> Any:
    """numpy scalars and arrays as plain Python for ``json.dumps``; anything else is a bug."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"a store row holds a {type(obj).__name__}, which is not JSON")


def _row_line(row: dict[str, Any]) -> str:
    """One store line. Non-finite floats are written as NaN / Infinity (Python's json reads
    them back exactly; a strict JSON reader needs its allow-NaN option)."""
    return json.dumps(row, default=_to_json) + "\n"


#: The third-party libraries whose code can change a trial's numbers, by distribution
#: name. A test checks that every third-party module rockid imports is listed here.
NUMERIC_DEPENDENCIES = ("numpy", "scipy", "pandas", "statsmodels", "scikit-learn", "pysindy",
                        "numba", "llvmlite", "matplotlib")


def dependency_versions() -> dict[str, str]:
    """Installed version of each numeric dependency (``"absent"`` when not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for dist in NUMERIC_DEPENDENCIES:
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "absent"
    return out


def code_fingerprint() -> str:
    """A hash of rockid's own sources, Python's version and the numeric libraries' versions.

    Stored trials are reused only by the code that made them: a changed
    estimator, or an upgraded pysindy, statsmodels or numba under it, must not
    mix its numbers with an older one's.
    """
    import hashlib
    import platform

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    deps = " ".join(f"{k} {v}" for k, v in sorted(dependency_versions().items()))
    h.update(f"{deps} python {platform.python_version()}".encode())
    return h.hexdigest()[:16]


def _read_meta(store: Path) -> dict[str, Any]:
    import json

    side = store.with_suffix(".meta.json")
    return json.loads(side.read_text()) if side.exists() else {}


def _write_meta(store: Path, meta: dict[str, Any]) -> None:
    """Write the store's side file only when it changes (a resumed run leaves it alone)."""
    import json

    side = store.with_suffix(".meta.json")
    text = json.dumps(meta, indent=1, sort_keys=True) + "\n"
    if not side.exists() or side.read_text() != text:
        side.write_text(text)


def _set_aside(path: Path, tag: str) -> Path:
    """Rename ``path`` to ``STEM.TAG.stale[.N]SUFFIX``, a name no earlier set-aside file has.

    Run under the OUT lock, so the first free number is still free when taken:
    a second ``--fresh`` keeps the first set-aside store as it was.
    """
    n = 1
    while True:
        dest = path.with_name(f"{path.stem}.{tag}.stale{f'.{n}' if n > 1 else ''}{path.suffix}")
        if not dest.exists():
            path.replace(dest)
            return dest
        n += 1


def _check_store(store: Path, fresh: bool, quiet: bool) -> None:
    """Set aside a store made by other code (or all of it with ``fresh``); under the OUT lock."""
    fp = code_fingerprint()
    meta = _read_meta(store)
    old = meta.get("fingerprint")
    legacy = store.with_suffix(".csv")
    if store.suffix != ".csv" and legacy.exists():  # the CSV store of rockid before trials.jsonl
        kept = _set_aside(legacy, old or "unknown")
        if not quiet:
            print(f"rockid: note: {legacy.name} is an earlier rockid's store; its trials are "
                  f"kept as {kept.name} and computed again", file=sys.stderr)
        if not (store.exists() and store.stat().st_size):
            meta = {}
    if store.exists() and store.stat().st_size:
        if fresh or old != fp:
            kept = _set_aside(store, old or "unknown")
            meta = {}
            if not quiet:
                why = "--fresh" if fresh else "the code changed since these trials were run"
                print(f"rockid: note: {why}; the old trials are kept as {kept.name}",
                      file=sys.stderr)
    else:
        meta = {}
    meta["fingerprint"] = fp
    _write_meta(store, meta)


def store_provenance(store: Path) -> dict[str, Any]:
    """How the stored trials were computed: seconds of wall time spent on them, and on what.

    Kept beside the store, so a report rebuilt from a complete store says the
    same thing as the run that computed it (and leaves a clone's files unchanged).
    """
    meta = _read_meta(store)
    return {"compute_s": float(meta.get("compute_s", 0.0)),
            "workers": meta.get("workers", "")}


#: (thread, OUT folder) whose lock is held, with how many times it was taken (re-entrant
#: per thread: another thread of the process waits on the flock like another process)
_HELD: dict[tuple[int, str], int] = {}


def _unwritable(exc: OSError) -> bool:
    """A permission refusal or a read-only file system (root meets EPERM on immutable files)."""
    return isinstance(exc, PermissionError) or exc.errno == errno.EROFS


@contextlib.contextmanager
def out_lock(out: Path) -> Iterator[None]:
    """Hold ``OUT/.lock`` (``fcntl.flock``): one ``rockid bench`` at a time writes into OUT.

    A second bench on the same folder says which process holds it and waits
    for it (said even with ``--quiet``: a silent wait looks like a hang), then
    finds its trials stored. Re-entrant within a process. The
    holder removes the file when done (a clone's report folder stays clean); a
    waiter that then gets the lock on the removed file sees it is not the one
    at the path and takes the new one. A folder that cannot be written gives
    one line: the report cannot be written there.
    """
    out = Path(out)
    held = (threading.get_ident(), str(out.resolve()))
    if held in _HELD or fcntl is None:  # no flock (not POSIX): readers dedupe by digest anyway
        _HELD[held] = _HELD.get(held, 0) + 1
        try:
            yield
        finally:
            _HELD[held] -= 1
            if not _HELD[held]:
                del _HELD[held]
        return
    path = out / ".lock"
    try:
        out.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
                print(f"rockid: another rockid bench is writing {out} (pid {pid}); "
                      "waiting for it to finish (or use another --out)", file=sys.stderr,
                      flush=True)
                fcntl.flock(fd, fcntl.LOCK_EX)
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed this file when it finished: lock the new one
    except OSError as exc:
        if not _unwritable(exc):
            raise
        raise InputError(f"cannot write in {out} ({exc.strerror}), so its report cannot be "
                         "written there; use another --out") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[held] = 1
        try:
            yield
        except OSError as exc:  # a read-only report file, or a store with rows to add
            if not _unwritable(exc):
                raise
            raise InputError(f"cannot write {exc.filename or out} ({exc.strerror}); "
                             "use another --out") from None
        finally:
            del _HELD[held]
            with contextlib.suppress(OSError):  # still holding the lock: no one else has it
                path.unlink(missing_ok=True)
    finally:
        os.close(fd)


@dataclass(frozen=True)
class GridTask:
    """A grid trial with what scoring it needs (the true cycle and the bound)."""

    trial: Trial
    truth_lc: dict[str, float] | None
    bound: dict[str, float] | None

    @property
    def key(self) -> str:
        return self.trial.key

    @property
    def digest(self) -> str:
        # the cycle and the bound follow from the trial's case and variant (and the code)
        return self.trial.digest


def score_grid_task(task: GridTask) -> dict[str, Any]:
    """A grid trial's row: its record made (``grid.make_record``) and its fit scored."""
    record, clean = make_record(task.trial.case, task.trial.variant, task.trial.seed)
    return score_trial(task.trial, record, clean, task.truth_lc, task.bound)


def _call(payload: tuple[Callable[[Any], dict[str, Any]], Any]) -> dict[str, Any]:
    """The task's row, with the readable key and the digest the store matches it by."""
    worker, task = payload
    warnings.filterwarnings("ignore")
    return {"key": task.key, "digest": task.digest, **worker(task)}


#: the signals a worker must not take with the parent's handlers, between fork and initializer
_GUARDED = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def _die_with_parent(parent: int | None) -> None:
    """Pool initializer: a worker dies with the bench that started it (SIGTERM, SIGHUP, kill -9).

    On Linux the kernel sends the worker SIGKILL when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); elsewhere a thread polls ``getppid``. A
    parent that died before this ran is seen by ``getppid`` (the worker was
    re-parented). The workers keep no state worth a clean exit: the parent
    writes the store. SIGTERM and SIGHUP get their default action back (a
    forked worker inherits the parent's handlers, which would only interrupt
    the task and keep the worker alive); SIGINT is ignored.
    """
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)
    # Ctrl-C reaches the whole process group: the bench stops and kills its workers, which
    # would otherwise each print a KeyboardInterrupt traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # blocked by _run_pool while it forked us
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _GUARDED)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            armed = False
    ppid = os.getppid()
    if parent is not None and ppid != parent:
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == ppid:
                time.sleep(1.0)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()


@contextlib.contextmanager
def _interrupt_on_term() -> Iterator[None]:
    """SIGTERM and SIGHUP stop the run as Ctrl-C does (``KeyboardInterrupt``).

    So the pool's workers are killed rather than left running, and what the
    run spent is still added to the store's side file. Only the main thread
    can set signal handlers; elsewhere (a caller's thread) nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    old = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _run_pool(payloads: list[tuple[Callable, Any]], jobs: int,
              keep: Callable[[dict[str, Any]], None]) -> None:
    """Run payloads on ``jobs`` local processes; on any exception kill the workers, then raise."""
    ctx = multiprocessing.get_context()
    # a forked or spawned worker's parent is this process (a forkserver's is the server)
    parent = os.getpid() if ctx.get_start_method() in ("fork", "spawn") else None
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_die_with_parent,
                               initargs=(parent,))
    futures = []
    try:
        # the workers are started by submit; they inherit the parent's handlers until their
        # initializer runs, so the signals wait (blocked) until then: a Ctrl-C at that moment
        # reaches the parent once submit is done, and no worker
        masked = hasattr(signal, "pthread_sigmask")
        old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _GUARDED) if masked else None
        try:
            futures = [pool.submit(_call, p) for p in payloads]
        finally:
            if masked:
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        for fut in as_completed(futures):
            keep(fut.result())
    except BaseException:
        for fut in futures:
            fut.cancel()
        # the running tasks would otherwise be finished first (seconds to minutes); the
        # executor has no public way to stop them, its process table is the only handle
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_trials(trials: list[Trial], store: Path, truth_lc: dict, crlb: dict, *, jobs: int = 1,
               scheduler: str | None = None, quiet: bool = False,
               fresh: bool = False) -> tuple[int, float]:
    """Run every grid trial not already in ``store``; returns (trials run now, seconds)."""
    tasks = [GridTask(t, truth_lc.get(t.case.name), crlb.get((t.case.name, t.variant.name)))
             for t in trials]
    return run_tasks(tasks, store, score_grid_task, jobs=jobs, scheduler=scheduler,
                     quiet=quiet, fresh=fresh)


def run_tasks(tasks: list[Any], store: Path, worker: Callable[[Any], dict[str, Any]], *,
              jobs: int = 1, scheduler: str | None = None, quiet: bool = False,
              fresh: bool = False) -> tuple[int, float]:
    """Run every task (anything with a readable ``key`` and a ``digest``) not already in ``store``.

    ``worker(task)`` returns the task's row (a flat dict of JSON values); it must
    be a module-level function so that worker processes and Dask can pickle it.
    Rows are appended as JSON lines and flushed one by one, so a killed run
    loses only what was in flight; a stored row counts for the task of the same
    digest only, so a changed case (or noise level, or setting) is computed
    again whatever its name. The store is reused only when the same code made
    it (``code_fingerprint``); ``fresh`` sets it aside and recomputes everything.
    All of it runs under ``out_lock`` of the store's folder. Returns (tasks run
    now, seconds).
    """
    with out_lock(store.parent), _interrupt_on_term():
        _check_store(store, fresh, quiet)
        _set_aside_unreadable(store, quiet)
        done = {row["digest"] for row in _scan_store(store)[0]}
        unique = list({t.digest: t for t in tasks}.values())
        todo = [t for t in unique if t.digest not in done]
        progress = Progress(len(unique), "bench", done=len(unique) - len(todo), quiet=quiet,
                            unit="trials")
        t0 = time.perf_counter()
        if not todo:  # nothing to write: a read-only store re-reports as well
            return 0, time.perf_counter() - t0
        payloads = [(worker, t) for t in todo]
        jobs = max(1, min(jobs, len(todo)))
        where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} local process(es)"
        try:
            with open(store, "a") as fh:

                def keep(row: dict[str, Any]) -> None:
                    fh.write(_row_line(row))
                    fh.flush()
                    progress.step()

                if scheduler:
                    from dask.distributed import Client
                    from dask.distributed import as_completed as dask_completed

                    try:
                        client = Client(scheduler)
                    except Exception as exc:  # unreachable, or not a Dask scheduler there
                        raise InputError(f"--scheduler {scheduler}: no Dask scheduler reached "
                                         f"there ({type(exc).__name__}: {exc}); check the "
                                         "address, or run locally with --jobs") from None
                    try:
                        futures = client.map(_call, payloads, pure=False)
                        for fut in dask_completed(futures):
                            keep(fut.result())
                    finally:
                        client.close()
                elif jobs == 1:
                    for p in payloads:
                        keep(_call(p))
                else:
                    _run_pool(payloads, jobs, keep)
        finally:  # the time spent on the stored trials, kept with them (also when interrupted)
            meta = _read_meta(store)
            meta["compute_s"] = round(float(meta.get("compute_s", 0.0))
                                      + time.perf_counter() - t0, 1)
            meta["workers"] = where
            _write_meta(store, meta)
        return len(todo), time.perf_counter() - t0
