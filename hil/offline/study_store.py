"""The study directory of `hil study --out DIR`: one study at a time, of one configuration.

``DIR/study.json`` names the configuration whose runs and report the directory holds (seed,
number of prototypes, duration, exchange period, manoeuvre): a study of another configuration
is refused unless ``--overwrite`` is given (then the stored runs of the old one are removed
first, so none of them can end up in the new report). A directory made before ``study.json``
existed is read through the attributes of its stored runs. Brake configurations may be added
to a stored study (their runs are new files; the others are reused).

``DIR/.study.lock`` is held with an exclusive ``flock`` for as long as the study runs and
writes its report: a second study on the same directory is refused at once, naming the
process that holds it. The lock file stays (removing it would race with the next study); the
kernel drops the lock when the process ends, however it ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import h5py

from hil.link.errors import ConfigError

__all__ = ["LOCK_FILE", "STORE_FILE", "StudyStore", "store_identity"]

#: the configuration a study directory holds (JSON)
STORE_FILE = "study.json"
#: held with flock while a study writes into the directory
LOCK_FILE = ".study.lock"
#: a stored run's file name (hil.offline.study.run_name)
_RUN_FILE = re.compile(r"p\d{2,}-[a-z-]+\.h5")
#: identity keys -> the run attribute that carries the same fact (directories without STORE_FILE)
_RUN_ATTRS = {"seed": "study_seed", "duration_s": "duration_s",
              "exchange_period_s": "exchange_period_s", "scenario": "scenario"}


def store_identity(cfg: Any) -> dict[str, Any]:
    """What makes two studies the same study (``cfg``: a :class:`hil.offline.study.StudyConfig`);
    their runs and report can share a directory only if this is equal."""
    from hil.offline.study import scenario_attrs  # noqa: PLC0415  (study imports this module)

    scenario = scenario_attrs(cfg.scenario)
    return {"seed": int(cfg.seed), "prototypes": int(cfg.prototypes),
            "duration_s": float(cfg.duration), "exchange_period_s": float(cfg.exchange_period),
            "scenario": scenario["scenario"],
            "scenario_hash": scenario.get("scenario_hash", "")}


class StudyStore:
    """Context manager: lock ``out``, check (or write) its configuration, unlock on exit.

    Raises
    ------
    ConfigError
        (field ``--out``) the directory cannot be written or another study holds it; (field
        ``--overwrite``) it holds a study of another configuration and ``overwrite`` is False.
    """

    def __init__(self, out: Path, identity: dict[str, Any], *, overwrite: bool = False) -> None:
        self.out = Path(out)
        self.identity = dict(identity)
        self.overwrite = overwrite
        #: runs of another configuration removed on entry (with ``overwrite``)
        self.removed: list[Path] = []
        self._lock: TextIO | None = None

    def __enter__(self) -> StudyStore:
        self._acquire()
        try:
            self._check()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Release the lock (idempotent)."""
        if self._lock is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def _acquire(self) -> None:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            lock = (self.out / LOCK_FILE).open("a+", encoding="utf-8")
        except OSError as err:
            raise ConfigError(f"cannot write into {self.out} ({err.strerror or err}); expected "
                              f"a directory the study can write its runs and report to",
                              field="--out") from err
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "?"
            lock.close()
            raise ConfigError(f"another hil study (pid {holder}) is writing into {self.out}; "
                              f"wait for it to end or choose another --out",
                              field="--out") from None
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        self._lock = lock

    def _check(self) -> None:
        stored, where = self._stored_identity()
        differs = {k: (stored[k], v) for k, v in self.identity.items()
                   if k in stored and stored[k] != v}
        if differs and not self.overwrite:
            listed = ", ".join(f"{k} {old!r} (now {new!r})" for k, (old, new) in differs.items())
            raise ConfigError(f"{self.out} holds a study of another configuration ({listed}; "
                              f"from {where}); pass --overwrite to replace its runs and "
                              f"report, or choose another --out", field="--overwrite")
        if differs:
            self.removed = [p for p in sorted((self.out / "runs").glob("p*-*.h5"))
                            if _RUN_FILE.fullmatch(p.name)]
            for path in self.removed:
                path.unlink()
        (self.out / STORE_FILE).write_text(json.dumps(self.identity, indent=1) + "\n",
                                           encoding="utf-8")

    def _stored_identity(self) -> tuple[dict[str, Any], str]:
        """The configuration the directory holds (empty: none) and where it was read."""
        path = self.out / STORE_FILE
        if path.exists():
            try:
                return dict(json.loads(path.read_text(encoding="utf-8"))), STORE_FILE
            except (OSError, ValueError) as err:
                raise ConfigError(f"{path} is not a study configuration ({err}); remove it "
                                  f"or choose another --out", field="--out") from err
        for run in sorted((self.out / "runs").glob("p*-*.h5")):
            try:
                with h5py.File(run, "r", locking=False) as f:
                    attrs = {k: (v.decode() if isinstance(v, bytes) else v)
                             for k, v in f.attrs.items()}
            except OSError:
                continue  # a run cut by a kill: says nothing
            found = {key: attrs[attr] for key, attr in _RUN_ATTRS.items() if attr in attrs}
            if "seed" in found:
                found["seed"] = int(found["seed"])
            for key in ("duration_s", "exchange_period_s"):
                if key in found:
                    found[key] = float(found[key])
            return found, f"runs/{run.name}"
        return {}, ""
