"""Header stamps are ROS time: simulated time in lockstep, the wall clock in realtime (epoch of
t = 0 plus t_k), with the epoch in run.json; the analysis reads a realtime bag of either kind,
wall-clock stamps or the run times older bags carry."""
import shutil
import struct

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer

from conftest import SCENARIOS
from el_analysis.recording import read_recording
from el_core.stamps import StampError, run_time_of, stamp_of
from el_experiment.run_dir import RunDir
from sysutil import el

EPOCH = 1_797_000_000_123_000_000


def test_a_stamp_and_its_run_time_are_inverse_and_sample_0_before_the_start_is_0():
    for t in (0, 5_000_000, 40_000_000_000):
        assert run_time_of(stamp_of(t, EPOCH), EPOCH) == t
        assert stamp_of(t, 0) == t and run_time_of(t, 0) == t
    assert run_time_of(0, EPOCH) == 0                       # an agent's sample 0, sent before the epoch
    with pytest.raises(StampError, match="before the run's start"):
        run_time_of(5_000_000, EPOCH)
    assert run_time_of(5_000_000, EPOCH, legacy=True) == 5_000_000


def _as_run_time_stamps(src, dst, epoch: int) -> None:
    """A copy of bag ``src`` whose samples carry run times, as bags recorded before realtime
    stamps were the wall clock: each sample's CDR header stamp (bytes 4..12) rewritten."""
    shutil.copytree(src, dst)
    (mcap_path,) = list(src.glob("*.mcap"))
    with open(mcap_path, "rb") as fin, open(dst / mcap_path.name, "wb") as fout:
        reader, writer = make_reader(fin), Writer(fout)
        writer.start()
        summary = reader.get_summary()
        for s in summary.schemas.values():
            writer.register_schema(s.name, s.encoding, s.data)
        ids = {}
        for c in summary.channels.values():
            ids[c.id] = writer.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata)
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            data = message.data
            if channel.topic.endswith(("/state", "/estimate")):
                sec, nsec = struct.unpack_from("<iI", data, 4)
                stamp = sec * 1_000_000_000 + nsec
                if stamp:
                    data = data[:4] + struct.pack("<iI", *divmod(stamp - epoch, 1_000_000_000)) + data[12:]
            writer.add_message(ids[channel.id], message.log_time, data, message.publish_time, message.sequence)
        writer.finish()


@pytest.mark.system
def test_a_realtime_run_stamps_on_the_wall_clock_and_old_and_new_bags_read_alike(tmp_path):
    data = yaml.safe_load((SCENARIOS / "paper.yaml").read_text())
    data.update(name="paper_200hz", communication_period_s=0.005, duration_s=1.5)
    sc_path = tmp_path / "paper_200hz.yaml"
    sc_path.write_text(yaml.safe_dump(data))
    out = tmp_path / "run"
    res = el("run", sc_path, "--mode", "realtime", "--out", out, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    epoch = RunDir(out).read_run_info()["start_wall_ns"]
    stamps = {}
    with open(next((RunDir(out).bag).glob("*.mcap")), "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages():
            if channel.topic == "/el/start":
                sec, nsec = struct.unpack_from("<iI", message.data, 4)
                assert sec * 1_000_000_000 + nsec == epoch
            elif channel.topic in ("/el/leader/state", "/el/agent_2/state", "/el/agent_2/errors"):
                sec, nsec = struct.unpack_from("<iI", message.data, 4)
                stamps.setdefault(channel.topic, []).append(sec * 1_000_000_000 + nsec)
    # Realtime stamps are ROS time: the wall clock, from the epoch of t = 0 on.
    assert min(stamps["/el/leader/state"]) == epoch
    assert sorted(stamps["/el/agent_2/state"])[:2][0] == 0          # sample 0, sent before the epoch
    assert all(s >= epoch for s in sorted(stamps["/el/agent_2/state"])[1:])
    assert all(s >= epoch for s in stamps["/el/agent_2/errors"][1:])
    assert max(stamps["/el/leader/state"]) - epoch <= 1_500_000_000
    new = read_recording(out)
    old_dir = tmp_path / "old"
    old_dir.mkdir()
    _as_run_time_stamps(RunDir(out).bag, RunDir(old_dir).bag, epoch)
    for name in ("run.json", "timeline.json"):
        shutil.copy(out / name, old_dir / name)
    old = read_recording(old_dir)
    assert not [p for p in new.problems if "grid" in p or "duplicate" in p], new.problems
    for name in ("q", "dq", "q0", "r_hat", "v_hat"):
        a, b = getattr(new.traj, name), getattr(old.traj, name)
        assert np.array_equal(a, b, equal_nan=True), name
    # Most of the run is there: a realtime run may miss a few leader samples, not the run.
    assert np.mean(~np.isnan(new.traj.q[:, :, 0])) > 0.95
