"""The recorder: bag files against independent readers, schema texts against the .msg files,
counts against what the nodes published, and what survives SIGKILL and SIGINT."""
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import SCENARIOS
from el_bag.bag import BagWriter, qos_dict
from el_bag.definitions import full_definition
from el_experiment.run_dir import RunDir
from sysutil import el, el_popen, node_pid, node_processes, wait_for_recorded_span, wait_for_simulated_time

SHARE = Path(sys.prefix) / "share"
RECORDED_TYPES = ["sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock",
                  "rcl_interfaces/msg/Log", "rcl_interfaces/msg/ParameterEvent", "std_msgs/msg/Header"]


def expected_definition(type_name: str) -> str:
    """rosbag2's layout rebuilt from the installed .msg files, field by field (not by regex)."""
    primitives = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
                  "uint32", "int64", "uint64", "string"}
    written = set()

    def deps(text, pkg):
        names = set()
        for line in text.splitlines():
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            t = line.split()[0].split("[")[0]
            if t.startswith("string<=") or t in primitives or "=" in t:
                continue
            if t.split("<=")[0] in primitives:
                continue
            names.add(t if "/" in t else f"{pkg}/{t}")
        return sorted(names)

    def text_of(name):
        parts = name.split("/")
        pkg, typ = parts[0], parts[-1]
        return (SHARE / pkg / "msg" / f"{typ}.msg").read_text()

    def walk(name):
        text = text_of(name)
        out = text
        for d in deps(text, name.split("/")[0]):
            if d not in written:
                written.add(d)
                out += "\n" + "=" * 80 + "\nMSG: " + d + "\n" + walk(d)
        return out
    return walk(type_name)


@pytest.mark.parametrize("type_name", RECORDED_TYPES)
def test_schema_text_is_what_rosbag2_stores(type_name):
    assert full_definition(type_name) == expected_definition(type_name)


def test_joint_state_schema_lists_header_and_time():
    text = full_definition("sensor_msgs/msg/JointState")
    assert text.startswith((SHARE / "sensor_msgs" / "msg" / "JointState.msg").read_text())
    assert [ln for ln in text.splitlines() if ln.startswith("MSG: ")] == ["MSG: std_msgs/Header",
                                                                          "MSG: builtin_interfaces/Time"]


def test_bag_writer_round_trip_with_both_readers(tmp_path):
    """A bag written here with a known message reads back the same through mcap-ros2 and rosbags."""
    from rclpy.serialization import serialize_message
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from el_msgs_shim import conventions as cv
    bag = BagWriter(RunDir(tmp_path).bag)
    bag.add_topic("/el/agent_1/state", "sensor_msgs/msg/JointState", [qos_dict("reliable", "volatile")])
    for k in range(50):
        bag.write("/el/agent_1/state", cv.encode_joint_bytes(1, k * 1_000_000, (k, -k), (0.5, 0.25), (1.0, 2.0)),
                  1_700_000_000_000_000_000 + k * 10)
    bag.write("/el/agent_1/state", serialize_message(cv.encode_joint(1, 50_000_000, (50, -50), (0.5, 0.25),
                                                                     (1.0, 2.0))), 1_700_000_000_000_000_500)
    bag.close()
    with open(bag.path, "rb") as fh:
        decoded = [(m.publish_time, list(d.position)) for _, _, m, d in
                   make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert decoded == [(k * 1_000_000, [float(k), float(-k)]) for k in range(51)]
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(RunDir(tmp_path).bag) as reader:
        assert reader.message_count == 51
        got = [store.deserialize_cdr(raw, c.msgtype).position.tolist() for c, _, raw in reader.messages()]
        assert reader.connections[0].ext.offered_qos_profiles[0].reliability.name.lower() == "reliable"
    assert got[-1] == [50.0, -50.0] and len(got) == 51
    meta = yaml.safe_load((RunDir(tmp_path).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["message_count"] == 51
    assert meta["relative_file_paths"] == ["bag_0.mcap"]
    assert meta["duration"]["nanoseconds"] == 500


def test_a_bag_split_at_its_size_is_whole_in_every_file_and_across_them(tmp_path):
    """rosbag2's max_bagfile_size: each file readable alone (its schemas, channels, scenario record
    and summary), rosbags reads the files as one bag, and no gap is claimed between them; a
    recorder started again after the split still states its own gap."""
    from rosbags.rosbag2 import Reader

    from el_analysis.recording import recording_gaps
    from el_msgs_shim import conventions as cv
    t0 = 1_700_000_000_000_000_000
    bag = BagWriter(RunDir(tmp_path).bag, max_file_bytes=20_000, compression="none")
    bag.add_metadata("el_scenario", {"name": "split"})
    bag.add_topic("/el/agent_1/state", "sensor_msgs/msg/JointState", [qos_dict("reliable", "volatile")])
    for k in range(600):
        bag.write("/el/agent_1/state", cv.encode_joint_bytes(1, k * 1_000_000, (k, -k), (0.5, 0.25), (1.0, 2.0)),
                  t0 + k * 1000)
        if k % 50 == 49:
            bag.flush()          # where the recorder's flush timer would close the chunk
    bag.close()
    files = sorted((RunDir(tmp_path).bag).glob("*.mcap"))
    assert len(files) >= 3
    counts = []
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert [m.name for m in reader.iter_metadata()][:1] == ["el_scenario"]
            counts.append(reader.get_summary().statistics.message_count)
        with open(f, "rb") as fh:
            first = next(iter(make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()))[3]
            assert first.header.stamp.sec * 10 ** 9 + first.header.stamp.nanosec == 1_000_000 * sum(counts[:-1])
    assert sum(counts) == 600
    meta = yaml.safe_load((RunDir(tmp_path).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f.name for f in files] and meta["message_count"] == 600
    assert [f["message_count"] for f in meta["files"]] == counts
    assert recording_gaps(tmp_path) == []
    with Reader(RunDir(tmp_path).bag) as reader:
        assert reader.message_count == 600 and sum(1 for _ in reader.messages()) == 600
    again = BagWriter(RunDir(tmp_path).bag, continue_split=True, max_file_bytes=20_000, compression="none")
    again.add_topic("/el/agent_1/state", "sensor_msgs/msg/JointState", [qos_dict("reliable", "volatile")])
    again.write("/el/agent_1/state", cv.encode_joint_bytes(1, 600_000_000, (0, 0), (0, 0), (0, 0)), t0 + 10 ** 9)
    again.close()
    assert len(recording_gaps(tmp_path)) == 1        # the restart, after the last file of the split


def test_a_recorder_killed_before_its_scenario_record_leaves_it_to_the_next_file(tmp_path):
    """A recorder SIGKILLed between creating its file and writing the scenario's record (a kill
    as soon as the launcher names it): the recorder started again completes that file, sees that no
    earlier file holds the record, and writes it into its own; the analysis reads the scenario
    from the first file that has one."""
    from el_analysis.recording import recorded_scenario_name
    from el_bag.bag import SCENARIO_RECORD
    bag_dir = RunDir(tmp_path).bag
    first = BagWriter(bag_dir, compression="none")
    first._stream.flush()                          # killed here: a header, nothing else
    again = BagWriter(bag_dir, continue_split=True, compression="none")
    assert [p.name for p in again.parts] == ["bag_0.mcap"] and not again.has_metadata(SCENARIO_RECORD)
    again.add_metadata(SCENARIO_RECORD, {"path": "paper.yaml", "yaml": "name: paper\n"})
    again.close()
    assert recorded_scenario_name(tmp_path) == "paper"
    third = BagWriter(bag_dir, continue_split=True, compression="none")
    assert third.has_metadata(SCENARIO_RECORD)     # a later restart writes it no more
    third.close()


@pytest.mark.cli
def test_unwritable_bag_directory_is_refused_before_start(tmp_path):
    blocked = tmp_path / "run"
    blocked.mkdir()
    (RunDir(blocked).bag).write_text("a file where the bag directory should be")
    res = el("run", SCENARIOS / "paper.yaml", "--duration", 1.0, "--out", blocked, timeout=60)
    assert res.returncode == 1
    assert "cannot write the bag" in res.stderr and str(RunDir(blocked).bag) in res.stderr
    assert not (RunDir(blocked).log("agent_1")).exists()


# -- whole system --

def _bag_messages(run_dir: Path):
    with open(RunDir(run_dir).bag / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = [(c.topic, m, d) for _, c, m, d in reader.iter_decoded_messages()]
    return summary, msgs


def test_bag_counts_equal_what_nodes_published(lockstep_run):
    published = {}
    for path in (RunDir(lockstep_run).reports).glob("*.json"):
        if path.stem != "recorder":
            for topic, n in json.loads(path.read_text())["published"].items():
                published[topic] = published.get(topic, 0) + n
    summary, msgs = _bag_messages(lockstep_run)
    in_bag = {}
    for topic, _, _ in msgs:
        in_bag[topic] = in_bag.get(topic, 0) + 1
    steps = 3001
    assert published["/el/agent_3/state"] == steps
    for topic, n in published.items():
        if n:
            assert in_bag.get(topic) == n, (topic, n, in_bag.get(topic))
    meta = yaml.safe_load((RunDir(lockstep_run).bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["message_count"] == len(msgs) == summary.statistics.message_count
    # A topic discovered but silent (e.g. /parameter_events) is listed with 0 messages, as rosbag2 does.
    listed = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert {t: n for t, n in listed.items() if n} == in_bag
    assert "/rosout" in in_bag and "/clock" in in_bag


def test_bag_values_equal_what_agents_sent(lockstep_run):
    """mcap-ros2's decoder and rosbags both read every message; the states are the agents' own record."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    _, msgs = _bag_messages(lockstep_run)
    for i in range(1, 6):
        with np.load(RunDir(lockstep_run).agent_samples(i)) as sent:
            states = [(m.publish_time, d) for t, m, d in msgs if t == f"/el/agent_{i}/state"]
            assert [p for p, _ in states] == [k * 1_000_000 for k in sent["k"]]
            assert np.array_equal(np.array([d.position for _, d in states]), sent["q"])
            assert np.array_equal(np.array([d.effort for _, d in states]), sent["effort"])
            est = [d for t, _, d in msgs if t == f"/el/agent_{i}/estimate"]
            assert np.array_equal(np.array([d.velocity for d in est]), sent["v_hat"])
    store = get_typestore(Stores.ROS2_JAZZY)
    n = 0
    with Reader(RunDir(lockstep_run).bag) as reader:
        for conn, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            n += 1
            if conn.topic == "/el/agent_2/estimate" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 5_000_000):
                with np.load(RunDir(lockstep_run).agent_samples(2)) as sent:
                    assert msg.position.tolist() == sent["r_hat"][5].tolist()
    assert n == len(msgs)


def test_schemas_in_bag_are_full_definitions(lockstep_run):
    summary, _ = _bag_messages(lockstep_run)
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == expected_definition(schema.name), schema.name
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        profiles = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert profiles and all({"reliability", "durability", "deadline"} <= set(p) for p in profiles)
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")


def _wait_recording(out: Path, pid_name: str, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        log = RunDir(out).log("recorder")
        progress = RunDir(out).progress("agent_1")
        # Recording, and simulated time moving (start-up is over).
        if log.exists() and "recording /el/agent_5/state" in log.read_text() and progress.exists() and \
                float(progress.read_text() or 0) > 0.05:
            pid = node_pid(out, pid_name)
            if pid:
                return pid
        time.sleep(0.05)
    raise AssertionError("the recorder never started recording")


@pytest.mark.system
@pytest.mark.slow
def test_recorder_killed_leaves_recoverable_file(tmp_path):
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    try:
        pid = _wait_recording(out, "recorder")
        wait_for_recorded_span(RunDir(out).bag / "bag_0.mcap", "/el/agent_1/state", 1.0)
        import os
        os.kill(pid, signal.SIGKILL)
        text, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode != 0 and "recorder" in text
    assert node_processes(out) == []
    # mcap names no error type for a missing footer (B017)
    with open(RunDir(out).bag / "bag_0.mcap", "rb") as fh, pytest.raises(Exception):  # noqa: B017
        make_reader(fh).get_summary()  # unfinished: no summary, no footer
    res = el("recover", out, timeout=120)
    assert res.returncode == 0, res.stderr
    with open(out / "bag_recovered" / "bag_recovered_0.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        times = [m.log_time for _, _, m, _ in reader.iter_decoded_messages(topics=["/el/agent_1/state"])]
    assert times, res.stdout
    assert (max(times) - min(times)) / 1e9 >= 1.0, res.stdout


@pytest.mark.system
@pytest.mark.slow
def test_sigint_leaves_finalized_indexed_bag(tmp_path):
    from rosbags.rosbag2 import Reader
    out = tmp_path / "run"
    run = el_popen("run", SCENARIOS / "paper.yaml", "--duration", 30, "--out", out)
    _wait_recording(out, "recorder")
    wait_for_simulated_time(out, 0.2)        # the run is moving: the bag has messages to index
    run.send_signal(signal.SIGINT)
    text, _ = run.communicate(timeout=60)
    assert run.returncode == 130, text
    assert node_processes(out) == []
    with open(RunDir(out).bag / "bag_0.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes and summary.statistics.message_count > 0
    with Reader(RunDir(out).bag) as reader:
        assert reader.message_count == summary.statistics.message_count
