"""The agent's step drivers, without ROS: lockstep runs the reference run's steps from the same
messages in any arrival order; realtime steps on a handed clock and treats stale data as a
missing edge."""
from dataclasses import replace

import numpy as np
import pytest

from conftest import SCENARIOS
from el_core.drivers import LockstepDriver, RealtimeDriver
from el_core.follower import AgentSample, SkeletonCore, gather_held_inputs
from el_core.graphs import Edge
from el_core.inbox import Inbox, Topology
from el_core.journal import JournalError, SampleJournal, StepLog, journal_arrays
from el_core.lateness import BIN_NS, MAX_NS, LatenessHistogram
from el_experiment.reference import make_follower, run_reference
from el_experiment.scenario import load_scenario

MS = 1_000_000


def _cut(seconds=0.05):
    return load_scenario(SCENARIOS / "paper.yaml").with_duration(seconds)


def test_lockstep_driver_fed_the_reference_samples_reproduces_the_reference_run():
    """Agent 3 alone, fed its neighbours' samples from the reference run newest-first within each
    step, emits exactly the reference run's samples of agent 3."""
    sc = _cut()
    ref = run_reference(sc)
    col = sc.agent_ids.index(3)
    emitted, done = [], []
    drv = LockstepDriver(make_follower(sc, 3), sc.n_steps, sc.controller.mu, emitted.append,
                         lambda: done.append(True), Inbox(3, sc.period_ns, horizon=80))
    drv.on_topology(Topology(0, -1, tuple(sc.topology.sensing_edges(0)), tuple(sc.topology.estimate_edges(0))))
    drv.begin()
    for k in range(sc.n_steps):
        for c, i in reversed(list(enumerate(sc.agent_ids))):
            if i != 3:
                drv.on_estimate(i, k, tuple(ref.r_hat[k, c]), tuple(ref.v_hat[k, c]))
                drv.on_state(i, k, tuple(ref.q[k, c]), tuple(ref.dq[k, c]))
        assert len(emitted) == k          # step k waits for the leader
        drv.on_leader(k, tuple(ref.q0[k]), tuple(ref.dq0[k]))
        assert len(emitted) == k + 1
    assert done == [True]
    got = np.array([s.q for s in emitted])
    assert np.array_equal(got, ref.q[1:, col])
    assert np.array_equal(np.array([s.v_hat for s in emitted]), ref.v_hat[1:, col])


def test_realtime_driver_steps_on_its_clock_and_drops_stale_neighbours():
    sc = _cut()
    epoch = 10_000 * MS
    emitted = []
    drv = RealtimeDriver(make_follower(sc, 2), sc.n_steps, sc.controller.mu, emitted.append, lambda: None,
                         sc.period_ns, stale_periods=5)
    assert drv.tick_period_ns == sc.period_ns and not drv.ready_to_tick()
    drv.begin()
    drv.set_epoch(epoch)
    assert drv.ready_to_tick()
    # Edges of other agents are in force too; only agent 2's in-edges count as missing data.
    drv.on_topology(Topology(0, -1, (Edge(1, 2, 5.0), Edge(3, 4, 5.0)), (Edge(1, 2, 5.0),)))
    drv.on_state(1, 0, (1.0, 1.0), (0.0, 0.0))
    drv.on_estimate(1, 0, (0.5, 0.5), (0.0, 0.0))
    assert drv.tick(epoch - 1) is False and emitted == []      # before t = 0
    drv.tick(epoch + 3 * MS + 10)                              # steps 0, 1, 2 are due
    assert [s.k for s in emitted] == [1, 2, 3]
    assert drv.report() == {}                                  # one tick: no rate yet
    drv.tick(epoch + 12 * MS)                                  # steps 3 .. 11
    assert drv.last_tick_ns == epoch + 12 * MS and emitted[-1].k == 12
    # The same core stepped by hand: agent 1's sample 0 is held while it is at most 5 periods
    # old (t_k <= 5 ms), after that the step runs as if the edge were not in force.
    core = make_follower(sc, 2)
    edge = (Edge(1, 2, 5.0),)
    held = {1: AgentSample(1, 0, (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), (0.5, 0.5), (0.0, 0.0))}
    for k in range(12):
        fresh = k <= 5
        core.step(gather_held_inputs(2, edge if fresh else (), edge if fresh else (),
                                     {1: replace(held[1], k=k)} if fresh else {}, sc.controller.mu))
        assert core.sample() == emitted[k], k
    rep = drv.report()["realtime"]
    assert rep["ticks"] == 2 and rep["asked_rate_hz"] == 1000.0 and rep["lateness_p50_ms"] >= 0
    # More than a period after t_(k+1): steps 0, 1 (run at 3 ms) and 3 .. 9 (run at 12 ms).
    assert rep["late_steps_fraction"] == 9 / 12
    assert rep["lateness_max_ms"] == 8.0 and rep["steps_timed"] == 12   # step 3, due at 4 ms, ran at 12
    # Steps 6 .. 11 had agent 1's edges in force but its sample was stale: missing data.
    assert rep["missing_data_steps"] == 6
    assert rep["missing_data_by_edge"] == {"estimate 1->2": 6, "sensing 1->2": 6}
    assert drv.tick(epoch + 10_000 * MS) is True and emitted[-1].k == sc.n_steps


def test_realtime_driver_uses_no_edge_once_the_last_topology_ran_out():
    """The topology manager gone: its last update holds until valid_until, then no edge is known
    to be in force and none is used (the observer dead-reckons, the controller follows it)."""
    sc = _cut()
    epoch = 10_000 * MS
    emitted = []
    drv = RealtimeDriver(make_follower(sc, 2), sc.n_steps, sc.controller.mu, emitted.append, lambda: None,
                         sc.period_ns, stale_periods=1000)
    drv.begin()
    drv.set_epoch(epoch)
    drv.on_topology(Topology(0, 5 * MS, (Edge(1, 2, 5.0),), (Edge(1, 2, 5.0),)))
    for k in range(12):
        drv.on_state(1, k, (1.0, 1.0), (0.0, 0.0))
        drv.on_estimate(1, k, (0.5, 0.5), (0.0, 0.0))
    drv.tick(epoch + 12 * MS)
    core = make_follower(sc, 2)
    edge = (Edge(1, 2, 5.0),)
    for k in range(12):
        held = AgentSample(1, k, (1.0, 1.0), (0.0, 0.0), (0.0, 0.0), (0.5, 0.5), (0.0, 0.0))
        used = edge if k < 5 else ()
        core.step(gather_held_inputs(2, used, used, {1: held}, sc.controller.mu))
        assert core.sample() == emitted[k], k
    drv.tick(epoch + 13 * MS)
    rep = drv.report()["realtime"]
    assert rep["steps_without_topology"] == 8 and rep["missing_data_steps"] == 0


def test_skeleton_core_sends_the_same_sample_one_step_on():
    """bench limit's agent: the message pattern of the real one (same fields, same sizes), no
    mathematics: its state never moves."""
    sc = _cut()
    spec = sc.agent(2)
    core = SkeletonCore(2, spec.model, spec.disturbance, spec.q0, spec.dq0, spec.r_hat0, spec.v_hat0,
                        sc.controller, sc.observer, sc.period_s, sc.substeps)
    first = core.sample()
    later = [core.step(None) for _ in range(3)]
    assert [s.k for s in later] == [1, 2, 3]
    assert all((s.q, s.dq, s.r_hat, s.v_hat, s.effort) == (first.q, first.dq, first.r_hat, first.v_hat, first.effort)
               for s in later)
    assert make_follower(sc, 2).step(gather_held_inputs(2, (), (), {}, sc.controller.mu)).q != first.q


def _journal_of(path, samples, dof=2):
    journal = SampleJournal(path, 3, dof)
    for s in samples:
        journal.append(s)
    journal.close()


def _sample(k, dof=2):
    v = tuple(float(k + j) for j in range(dof))
    return AgentSample(3, k, v, v, v, v, v)


@pytest.mark.parametrize("dof", [2, 7])
def test_a_journal_resumes_from_its_last_whole_record_and_refuses_a_damaged_one(tmp_path, dof):
    path = tmp_path / "agent_3.journal"
    _journal_of(path, [_sample(k, dof) for k in range(5)], dof)
    data = bytearray(path.read_bytes())
    # Opened, the journal keeps every whole record, its resume point too (sent again, not written again).
    assert [s.k for s in SampleJournal(path, 3, dof).past] == [0, 1, 2, 3, 4]
    assert path.read_bytes() == bytes(data)
    size = len(data) // 5
    path.write_bytes(bytes(data[:-3]))                       # the last record cut by the death
    assert SampleJournal(path, 3, dof).past[-1] == _sample(3, dof)
    torn = bytearray(data)
    torn[-10] ^= 0xFF                                        # the last record torn: dropped too
    path.write_bytes(bytes(torn))
    assert [s.k for s in SampleJournal(path, 3, dof).past] == [0, 1, 2, 3]
    damaged = bytearray(data)
    damaged[2 * size + 9] ^= 0x01                            # a record before the last: refused
    path.write_bytes(bytes(damaged))
    with pytest.raises(JournalError, match=r"record 2 of 5 fails its checksum"):
        SampleJournal(path, 3, dof)
    other = tmp_path / "other.journal"
    _journal_of(other, [_sample(7, dof)], dof)               # another run's: refused
    with pytest.raises(JournalError, match="record 0 is step 7"):
        SampleJournal(other, 3, dof)


@pytest.mark.parametrize("dof", [2, 6])
def test_a_journal_keeps_only_its_last_samples_in_memory_and_reads_back_as_arrays(tmp_path, dof):
    path = tmp_path / "agent_3.journal"
    _journal_of(path, [_sample(k, dof) for k in range(50)], dof)
    arrays = journal_arrays(path, dof)           # what the agent's npz holds at its end
    assert arrays["k"].tolist() == list(range(50))
    for name in ("q", "dq", "effort", "r_hat", "v_hat"):
        assert arrays[name].shape == (50, dof)
        assert arrays[name][17].tolist() == list(getattr(_sample(17, dof), name))
    resumed = SampleJournal(path, 3, dof, keep=4)
    assert resumed.past_count == 50 and [s.k for s in resumed.past] == [46, 47, 48, 49]
    resumed.append(_sample(49, dof))             # the resume point, sent once more: held already
    resumed.close()                              # a process that dies before it steps loses nothing
    assert journal_arrays(path, dof)["k"].tolist() == list(range(50))
    again = SampleJournal(path, 3, dof, keep=4)
    again.append(_sample(50, dof))
    again.close()
    assert journal_arrays(path, dof)["k"].tolist() == list(range(51))


def test_lateness_quantiles_stay_within_one_bin_in_bounded_memory():
    rng = np.random.default_rng(3)
    period = 1_000_000
    values = np.concatenate([rng.exponential(300_000, 20_000), [450_000_000]]).astype(np.int64)
    hist = LatenessHistogram(period)
    for v in values.tolist():
        hist.add(v)
    assert len(hist.bins) == MAX_NS // BIN_NS + 1            # the same memory for any number of steps
    ranked = np.sort(values)
    for q in (0.5, 0.9, 0.99):
        exact = ranked[int(len(values) * q)]
        assert exact <= hist.quantile_ns(q) <= exact + BIN_NS, q
    s = hist.summary()
    assert s["lateness_max_ms"] == 450.0 and s["steps_timed"] == len(values)
    assert s["late_steps_fraction"] == np.count_nonzero(values > period) / len(values)
    assert LatenessHistogram(period).summary()["lateness_p99_ms"] is None


def test_a_long_journal_is_read_back_a_block_at_a_time_with_only_its_last_samples_kept(tmp_path, monkeypatch):
    """A journal many read blocks long: every record is checked (a damaged one in an early block
    is refused), the last ``keep`` are the resume point's, and a torn last record is dropped."""
    import el_core.journal as journal
    monkeypatch.setattr(journal, "READ_BLOCK_RECORDS", 7)
    path = tmp_path / "agent_1.journal"
    j = SampleJournal(path, 1, 2, keep=5)
    for k in range(100):
        j.append(AgentSample(1, k, (k, 0.0), (0.0, k), (1.0, 1.0), (0.5, 0.5), (0.0, 0.0)))
    j.close()
    again = SampleJournal(path, 1, 2, keep=5)
    assert again.past_count == 100 and [s.k for s in again.past] == [95, 96, 97, 98, 99]
    again.close()
    data = bytearray(path.read_bytes())
    size = len(data) // 100
    with open(path, "ab") as fh:
        fh.write(bytes(data[-size:])[: size // 2])   # a torn record after the last whole one
    torn = SampleJournal(path, 1, 2, keep=3)
    assert torn.past_count == 100 and torn.past[-1].k == 99
    torn.close()
    data = bytearray(path.read_bytes())
    data[10 * size + 3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(JournalError, match="record 10 of"):
        SampleJournal(path, 1, 2, keep=3)


def test_a_step_log_counts_every_step_sent_keeps_its_tail_and_drops_a_torn_write(tmp_path):
    """The leader's journal: a realtime leader skips the ticks it missed, so the count of steps
    it sent is not its last step; a write cut by the death of the process is dropped, and a file
    whose steps do not rise is refused."""
    path = tmp_path / "leader.journal"
    log = StepLog(path, keep=4)
    assert log.past_count == 0 and log.last is None
    sent = [0, 1, 2, 5, 6, 9, 10, 11]
    for k in sent:
        log.append(k)
    log.close()
    with open(path, "ab") as fh:
        fh.write(b"\x07\x00\x00")            # torn
    again = StepLog(path, keep=4)
    assert again.past_count == len(sent) and again.past == [6, 9, 10, 11] and again.last == 11
    again.append(12)
    again.close()
    assert StepLog(path, keep=100).past == [*sent, 12]
    path.write_bytes(np.array([0, 3, 2], "<i8").tobytes())
    with pytest.raises(JournalError, match="do not rise"):
        StepLog(path, keep=10)


def test_the_recorder_remembers_as_many_messages_as_the_deepest_history_sent_again(tmp_path):
    """A realtime node started again sends its whole history (seconds of samples, more than 256):
    every one of them is a repeat, and memory is a digest per message, not the message."""
    from el_bag.bag import RecentMessages
    from el_msgs_shim.conventions import leader_writer_qos, repeat_window
    assert repeat_window("lockstep", 1e-3) == 256
    depth = repeat_window("realtime", 5e-3)
    assert depth >= leader_writer_qos("realtime", 5e-3).depth > 256
    recent = RecentMessages(depth)
    history = [k.to_bytes(8, "little") * 100 for k in range(depth)]
    assert not any(recent.seen("/el/leader/state", m) for m in history)
    assert all(recent.seen("/el/leader/state", m) for m in history)
    assert not recent.seen("/el/leader/state", b"new")
    assert recent.seen("/el/leader/state", history[-1]) and not recent.seen("/el/leader/state", history[0])
