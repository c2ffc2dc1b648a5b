"""The run file: one self-contained file that makes several machines' launchers one run.

``scripts/el run-file SCENARIO FILE`` writes it; ``scripts/el run --run-file FILE --nodes NAMES``
on each machine starts that machine's nodes as part of the run. It holds the run's id, domain,
mode and duration, the discovery server and network interfaces (if any), the scenario's whole
text (so that every machine runs exactly the same one) and the run's secret key, with which every
node authenticates what it publishes. It is JSON, written readable by its owner only, and ends in
a SHA-256 checksum of the rest, so a truncated or edited copy is refused rather than half used.

Every refusal is one line, :class:`RunFileError`, naming the file and what is wrong. Free of ROS.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
import stat
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from el_experiment.fields import FileError
from el_experiment.scenario import Scenario, parse_scenario_text, scenario_text

FORMAT = "el-run-file/1"
MODES = ("lockstep", "realtime")
MAX_RUN_FILE_BYTES = 4 * 1024 * 1024
FIELDS = ("format", "run_id", "created", "domain_id", "mode", "duration_s", "discovery_server", "interfaces",
          "scenario_name", "scenario_source", "scenario_text", "key")


class RunFileError(FileError):
    """A run file that cannot be used; the message names the file and the reason."""


@dataclass(frozen=True)
class RunFile:
    """What a run file holds (module docstring). ``key`` is hex; ``interfaces`` names the network
    interfaces the nodes may use (empty: any)."""

    run_id: str
    domain_id: int
    mode: str
    duration_s: float
    scenario_name: str
    scenario_source: str
    scenario_text: str
    key: str
    discovery_server: str | None = None
    interfaces: tuple[str, ...] = ()
    created: str = ""
    open_control: bool = False   # take unsealed operator changes from anyone on the domain (el_msgs_shim.operator)

    def scenario(self, path: Path) -> Scenario:
        """The run's scenario, its text written to ``path`` (the nodes read it there) and parsed."""
        path.write_text(self.scenario_text)
        sc = parse_scenario_text(self.scenario_text, str(path), default_name=self.scenario_name)
        return sc.with_duration(self.duration_s) if abs(self.duration_s - sc.duration_s) > 1e-12 else sc

    def same_scenario(self, sc: Scenario) -> bool:
        """Whether ``sc``, given beside the run file, is the run's scenario: the same text."""
        try:
            return Path(sc.source).read_text() == self.scenario_text
        except OSError:
            return False


def new_run_file(sc: Scenario, domain_id: int, mode: str, duration_s: float | None = None,
                 discovery_server: str | None = None, interfaces: tuple[str, ...] = (),
                 open_control: bool = False, key: str | None = None, run_id: str | None = None) -> RunFile:
    """A new run of ``sc``: a fresh id and a fresh 256-bit key (unless given)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    return RunFile(run_id=run_id or uuid.uuid4().hex, domain_id=domain_id, mode=mode,
                   duration_s=float(duration_s if duration_s is not None else sc.duration_s),
                   scenario_name=sc.name, scenario_source=str(Path(sc.source).resolve()),
                   scenario_text=scenario_text(sc), key=key or secrets.token_hex(32),
                   discovery_server=discovery_server, interfaces=tuple(interfaces), open_control=open_control,
                   created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))


def _checksum(doc: dict) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def write_run_file(rf: RunFile, path: Path) -> None:
    """Write ``rf`` to ``path``, mode 0600 from its creation (never readable by others, not even
    for an instant), replacing an earlier file whole."""
    doc = {"format": FORMAT, "run_id": rf.run_id, "created": rf.created, "domain_id": rf.domain_id,
           "mode": rf.mode, "duration_s": rf.duration_s, "discovery_server": rf.discovery_server,
           "interfaces": list(rf.interfaces), "scenario_name": rf.scenario_name,
           "scenario_source": rf.scenario_source, "scenario_text": rf.scenario_text, "key": rf.key,
           "open_control": rf.open_control}
    doc["checksum"] = _checksum(doc)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_run_file(path: Path) -> RunFile:
    """The run file at ``path``; :class:`RunFileError` for one that is missing, unreadable, readable
    by others, too large, truncated, not JSON, of another format, or changed since it was written."""
    path = Path(path)
    fail = lambda reason: RunFileError(str(path), "(run file)", reason)  # noqa: E731
    try:
        st = path.stat()
    except OSError as exc:
        raise fail(f"cannot be read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise fail("is not a regular file")
    if st.st_mode & 0o077:
        raise fail(f"may be read by others (mode {stat.S_IMODE(st.st_mode):04o}): it holds the run's key; "
                   f"chmod 600 {path}")
    if st.st_size > MAX_RUN_FILE_BYTES:
        raise fail(f"is larger than {MAX_RUN_FILE_BYTES} bytes: not a run file")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise fail(f"cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise fail(f"is truncated or not JSON ({exc})") from None
    return _from_doc(doc, fail)


def _from_doc(doc, fail) -> RunFile:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise fail(f"is not a run file of this project (format {got!r}, expected {FORMAT!r})")
    missing = [f for f in (*FIELDS, "checksum") if f not in doc]
    if missing:
        raise fail(f"lacks {', '.join(missing)}")
    body = {k: v for k, v in doc.items() if k != "checksum"}
    if doc["checksum"] != _checksum(body):
        raise fail("its checksum does not hold: it was changed after 'scripts/el run-file' wrote it")
    if not isinstance(doc["domain_id"], int) or not 0 <= doc["domain_id"] <= 101:
        raise fail(f"domain_id {doc['domain_id']!r} is not in 0..101")
    if doc["mode"] not in MODES:
        raise fail(f"mode {doc['mode']!r} is not one of {', '.join(MODES)}")
    if not isinstance(doc["key"], str) or len(doc["key"]) < 32:
        raise fail("its key is not a hex string of at least 128 bits")
    if not isinstance(doc.get("open_control", False), bool):
        raise fail(f"open_control {doc['open_control']!r} is not true or false")
    return RunFile(run_id=str(doc["run_id"]), domain_id=doc["domain_id"], mode=doc["mode"],
                   duration_s=float(doc["duration_s"]), scenario_name=str(doc["scenario_name"]),
                   scenario_source=str(doc["scenario_source"]), scenario_text=str(doc["scenario_text"]),
                   key=doc["key"], discovery_server=doc["discovery_server"],
                   interfaces=tuple(str(i) for i in doc["interfaces"] or ()), created=str(doc["created"]),
                   open_control=doc.get("open_control", False))
