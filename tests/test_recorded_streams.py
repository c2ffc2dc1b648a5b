"""The recorder's account of its sample streams (el_core.recorded) and what a recorder started
again learns of its predecessors' files (el_bag.bag.BagWriter.last_stamps): the progress never
claims a sample the bag lacks."""
from el_bag.bag import BagWriter, qos_dict
from el_core.recorded import RecordedStreams
from el_experiment.run_dir import RunDir
from el_msgs_shim import conventions as cv

STATE, ESTIMATE = "/el/agent_1/state", "/el/agent_1/estimate"


def test_a_stream_moves_only_over_contiguous_samples_and_names_its_gap():
    streams = RecordedStreams([STATE, ESTIMATE])
    assert streams.complete_to == -1
    for k in range(5):
        assert streams.add(STATE, k) and streams.add(ESTIMATE, k)
    assert streams.complete_to == 4
    assert not streams.add(STATE, 3)                        # a repeat
    for k in range(9, 12):                                  # a restarted writer's history begins at 9
        assert not streams.add(STATE, k)
    assert streams.last[STATE] == 4 and streams.gaps() == {STATE: (5, 8)}
    for k in range(5, 8):
        streams.add(STATE, k)
    assert streams.last[STATE] == 7 and streams.gaps() == {STATE: (8, 8)}
    assert streams.add(STATE, 8) and streams.last[STATE] == 11 and streams.gaps() == {}
    assert streams.complete_to == 4                         # the estimate is still at 4


def test_a_recorder_started_again_goes_on_from_where_the_earlier_files_end(tmp_path):
    t0 = 1_700_000_000_000_000_000
    bag = BagWriter(RunDir(tmp_path).bag, compression="none")
    for topic in (STATE, ESTIMATE):
        bag.add_topic(topic, "sensor_msgs/msg/JointState", [qos_dict("reliable", "transient_local")])
    for k in range(40):
        bag.write(STATE, cv.encode_joint_bytes(1, k * 1_000_000, (k, 0), (0, 0), (0, 0)), t0 + k)
        if k < 25:
            bag.write(ESTIMATE, cv.encode_joint_bytes(1, k * 1_000_000, (0, k), (0, 0), ()), t0 + k)
    bag.flush()
    del bag                                                 # the recorder dies: no summary written
    again = BagWriter(RunDir(tmp_path).bag, continue_split=True, compression="none")
    assert again.last_stamps() == {STATE: 39_000_000, ESTIMATE: 24_000_000}
    streams = RecordedStreams([STATE, ESTIMATE], {t: s // 1_000_000 for t, s in again.last_stamps().items()})
    assert streams.complete_to == 24
    # The estimate's writer died too, and its new history begins at 30: 25..29 are missing.
    for k in range(30, 41):
        streams.add(ESTIMATE, k)
    assert streams.complete_to == 24 and streams.gaps() == {ESTIMATE: (25, 29)}
    again.close()


def test_a_recorder_started_again_reads_only_the_last_two_files_whole(tmp_path, monkeypatch):
    """A long run's split bag: a recorder started again knows the earlier files from their
    summaries and metadata records (counts, the latest stamp of each topic) and reads only the
    last two whole, whose tails its writers' histories repeat."""
    import el_bag.bag as bagmod
    t0 = 1_700_000_000_000_000_000
    bag = BagWriter(RunDir(tmp_path).bag, max_file_bytes=20_000, compression="none")
    bag.add_topic(STATE, "sensor_msgs/msg/JointState", [qos_dict("reliable", "transient_local")])
    for k in range(800):
        bag.write(STATE, cv.encode_joint_bytes(1, k * 1_000_000, (k, 0), (0, 0), (0, 0)), t0 + k)
        if k % 50 == 49:
            bag.flush()
    bag.close()
    files = sorted((RunDir(tmp_path).bag).glob("*.mcap"))
    assert len(files) >= 4
    read_whole = []
    real = bagmod.BagWriter._complete
    monkeypatch.setattr(bagmod.BagWriter, "_complete", lambda self, path: read_whole.append(path.name) or real(self, path))
    again = BagWriter(RunDir(tmp_path).bag, continue_split=True, compression="none")
    assert read_whole == [f.name for f in files[-2:]]
    assert again.recorded() == {STATE: 800}
    assert again.last_stamps() == {STATE: 799_000_000}
    assert [p.last_stamp_ns[STATE] for p in again.parts][:-2] == [
        (sum(p.topics[STATE].count for p in again.parts[:i + 1]) - 1) * 1_000_000 for i in range(len(files) - 2)]
    again.close()
