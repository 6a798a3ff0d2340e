"""A recorded lockstep run replayed into a fresh controller, through DDS: state for state.

arm_sim, smc_controller and mcap_recorder as processes record 2 s of paper 000's motion in
lockstep; the bag is read back with mcap + mcap-ros2-support (not our reader); then bag_play
replays its joint_states alone in lockstep (``--wait-for effort_controller/commands``) into a
fresh controller with the same parameters. Law (5) has no memory beyond its design, so each
answer must equal the recorded one.
"""
from __future__ import annotations

import re
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from test_nodes import CTL, PAPER000, SIM, Probe, finish, stamp_ns, wait_until

DURATION = 2.0  # s of simulated motion: 1001 states at T = 2 ms
N_STATES = 1001
STATES, COMMANDS, REFERENCE = ('/joint_states', '/effort_controller/commands',
                               '/smc_controller/reference')


def read_with_mcap(bag):
    """{topic: [(log_time, publish_time, decoded message)]} in log-time order, read by mcap
    and mcap-ros2-support."""
    (path,) = bag.glob('*.mcap')
    by_topic = {}
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            by_topic.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, decoded))
    return by_topic


def answers_by_stamp(commands, references) -> dict:
    """{stamp of the state answered: torque} from a controller's commands and references: it
    publishes the command, then the reference with the state's stamp, once per answered state
    (a stop command may follow the last)."""
    assert len(references) <= len(commands) <= len(references) + 2
    return {stamp_ns(r): np.array(c.data) for c, r in zip(commands, references)}


def wait_quiet(received: list, count: int, quiet: float = 1.0, timeout: float = 30.0) -> None:
    """Until `received` holds `count` messages, or none came for `quiet` s."""
    deadline = time.monotonic() + timeout
    last, since = -1, time.monotonic()
    while len(received) < count and time.monotonic() < deadline:
        if len(received) != last:
            last, since = len(received), time.monotonic()
        elif time.monotonic() - since > quiet:
            return
        time.sleep(0.02)


def record_lockstep_run(ros, tmp_path):
    bag = tmp_path / 'run'
    rec = ros.start('tvsl_control.nodes.mcap_recorder', '--ros-args', '-p', f'output:={bag}',
                    '-p', f'topics:=[{STATES}, {COMMANDS}, {REFERENCE}]')
    ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)
    probe = Probe().start()
    try:
        node = probe.node
        wait_until(lambda: node.count_subscribers(COMMANDS) >= 1
                   and node.count_subscribers(REFERENCE) >= 1, 60.0, 'the recorder')
        # lockstep: arm_sim holds state 0 until the controller and the recorder subscribe
        sim = ros.start(SIM, '--ros-args', '--params-file', PAPER000,
                        '-p', f'duration:={DURATION}', '-p', 'wait_for_subscribers:=2')
        rc, sim_out = finish(ros, sim, timeout=120.0)
        assert rc == 0, sim_out
        wait_until(lambda: node.count_publishers(STATES) == 0, 10.0, 'arm_sim gone')
    finally:
        probe.close()
    outs = ros.stop(ctl) + ros.stop(rec)
    assert 'Traceback' not in outs, outs
    return bag


# its waits add up to 460 s at most (record_lockstep_run's and the replay's), over pytest.ini's 300
@pytest.mark.timeout(460 + 60)
def test_a_recorded_lockstep_run_replays_state_for_state(ros, tmp_path):
    bag = record_lockstep_run(ros, tmp_path)
    got = read_with_mcap(bag)
    commands, refs = got[COMMANDS], got[REFERENCE]
    first = {}  # a lockstep re-send (a state unanswered for 0.2 s) repeats a stamp
    for t, p, m in got[STATES]:
        first.setdefault(stamp_ns(m), (t, p, m))
    assert sorted(first) == [k * 2_000_000 for k in range(N_STATES)]
    states = [first[k] for k in sorted(first)]

    # -- log time = DDS reception time (rosbag2's), publish time = the source timestamp
    log = np.array([t for t, _, _ in states])
    pub = np.array([p for _, p, _ in states])
    for topic in (STATES, COMMANDS, REFERENCE):
        lat = np.array([t - p for t, p, _ in got[topic]]) * 1e-9
        print(f'{topic}: log - publish time median {np.median(lat) * 1e6:.0f} us, '
              f'max {lat.max() * 1e3:.2f} ms')
        assert lat.min() >= 0, f'{topic}: a message received before it was sent'
    assert np.all(np.diff(pub) > 0)
    # For the record (load-dependent, not asserted: test_recorder holds the reception times
    # deterministically): the recorder's callback times had 8-54 % of consecutive states
    # under 50 us apart in log time -- bursts for a replay at the recorded timing.
    close = np.mean(np.diff(log) < 50_000)
    print(f'consecutive states under 50 us apart in log time: {close:.1%}')

    # the recorded answer to state k is the torque arm_sim held over [k, k+1], state k+1's
    # effort (no effort limits here): what the plant applied, whatever the recorder heard
    recorded = {stamp_ns(a): np.array(b.effort) for (_, _, a), (_, _, b) in zip(states,
                                                                                states[1:])}
    commands_heard = answers_by_stamp([m for _, _, m in commands], [m for _, _, m in refs])
    assert all(np.array_equal(commands_heard[k], v) for k, v in recorded.items())

    # -- the replay: joint_states only, each waiting for the fresh controller's answer
    probe = Probe()
    cmds = probe.collect(Float64MultiArray, COMMANDS)
    answered = probe.collect(JointState, REFERENCE)
    probe.start()
    try:
        ctl = ros.start(CTL, '--ros-args', '--params-file', PAPER000)
        wait_until(lambda: probe.subs[REFERENCE].get_publisher_count() > 0
                   and probe.subs[COMMANDS].get_publisher_count() > 0, 60.0, 'the controller')
        # --rate 1000: the recorded spacing is no constraint, the answers set the pace
        play = ros.start('tvsl_control.nodes.bag_play', str(bag), '--topics', STATES,
                         '--rate', '1000', '--wait-for', 'effort_controller/commands',
                         '--wait-for-subscribers', '30')
        rc, play_out = finish(ros, play, timeout=180.0)
        assert rc == 0, play_out
        wait_quiet(answered, len(recorded))
        replayed = answers_by_stamp([c for _, c in cmds], [r for _, r in answered])
        ctl_out = ros.stop(ctl)
    finally:
        probe.close()
    print(play_out, ctl_out, sep='\n')
    m = re.search(r'(\d+) of (\d+) messages of /joint_states answered', play_out)
    assert m and int(m.group(2)) == N_STATES, play_out
    share = len(set(replayed) & set(recorded)) / len(recorded)
    print(f'the fresh controller answered {len(replayed)} of {N_STATES} states; '
          f'{share:.2%} of the recorded answers')
    assert share >= 0.99
    worst = max(float(np.max(np.abs(replayed[s] - recorded[s])))
                for s in set(replayed) & set(recorded))
    print(f'largest torque difference {worst:.3g} N m')
    assert worst <= 1e-9
