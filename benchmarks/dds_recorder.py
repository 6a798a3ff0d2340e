"""The recorder figure: mcap_recorder recording a 5 kHz JointState source through DDS."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .dds_common import Proc, _load, _node, _wait_for_text, domain_id, node_env, recorder_counts
from .harness import Result, Row, figure


def run_recorder(workdir: Path, *, lean: bool, rate: float, count: int) -> dict:
    """mcap_recorder recording /joint_states from a publisher at `rate` Hz: sent vs recorded,
    and the bag read back (every message, in order)."""
    from tvsl_control.bag.reader import read_bag
    workdir.mkdir(parents=True, exist_ok=True)
    env = node_env(domain_id(), lean)
    bag = workdir / 'bag'
    procs = {}
    try:
        procs['recorder'] = _node('mcap_recorder', '-p', f'output:={bag}', '-p',
                                  'topics:=[joint_states]', env=env, log=workdir / 'recorder.log')
        _wait_for_text(procs['recorder'], ['recording into'], 60.0, 'the recorder did not start')
        procs['source'] = Proc(['-m', 'benchmarks.dds_figures', 'publish', str(rate),
                                str(count), '--wait-log', str(workdir / 'recorder.log')],
                               env, workdir / 'source.log')
        procs['source'].wait(120.0 + 3 * count / rate)
        source = json.loads(procs['source'].text().strip().splitlines()[-1])
        time.sleep(0.5)
    finally:
        for name in ('source', 'recorder'):
            if name in procs:
                procs[name].stop()
    counts = recorder_counts(procs['recorder'].text())
    with read_bag(bag) as b:
        js = b.joint_states('/joint_states')
        seq = js.position[:, 0].astype(np.int64) if len(js) else np.zeros(0, np.int64)
    in_order = bool(len(seq) == count and np.array_equal(seq, np.arange(count)))
    return {'sent': source['sent'], 'rate': source['rate'], 'recorded': counts.get(
        '/joint_states', 0), 'in_bag': int(len(seq)), 'complete_in_order': in_order,
        'cpu': {k: p.cpu for k, p in procs.items()}}


def _publish(rate: float, count: int, wait_log: str | None) -> int:
    """The 5 kHz source: JointState i with position[0] = i on an absolute schedule."""
    from tvsl_control.nodes import codecs, dds
    dds.apply_dds_profile()
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bench_source')
    # the depth of arm_sim's publishers; a reader that falls 100 messages behind loses some
    pub = codecs.publisher(node.create_publisher(JointState, 'joint_states',
                                                 QoSProfile(depth=100)))
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() < 1 or (
            wait_log and 'subscribed to /joint_states' not in Path(wait_log).read_text()):
        if time.monotonic() > deadline:
            raise SystemExit('the recorder never subscribed')
        time.sleep(0.02)
    time.sleep(0.3)
    msg = JointState()
    msg.name = ['joint1', 'joint2', 'joint3']
    msg.velocity = [0.0, 0.0, 0.0]
    msg.effort = [0.0, 0.0, 0.0]
    period = 1.0 / rate
    t0 = time.monotonic()
    for i in range(count):
        target = t0 + i * period
        while True:
            now = time.monotonic()
            if now >= target:
                break
            if target - now > 3e-4:
                time.sleep(target - now - 2e-4)
        ns = int(i * period * 1e9)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.position = [float(i), 0.0, 0.0]
        pub.publish(msg)
    elapsed = time.monotonic() - t0
    try:
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    except Exception:  # noqa: BLE001
        pass
    print(json.dumps({'sent': count, 'seconds': elapsed,
                      'rate': (count - 1) / elapsed if elapsed > 0 else 0.0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0



@figure('dds_recorder', title='mcap_recorder at 5 kHz JointState', order=72,
        quick_note='quick mode: 2 s of messages, 1 run of each')
def recorder_figure(ctx) -> Result:
    repeat = 1 if ctx.quick else 3
    rate = 5000.0
    count = int(rate * (2.0 if ctx.quick else 10.0))
    tmp = Path(ctx.tmpdir)
    runs = {'lean': [], 'default': []}
    load0 = _load()
    for i in range(repeat):
        for kind in runs:
            r = run_recorder(tmp / f'rec_{kind}_{i}', lean=kind == 'lean', rate=rate, count=count)
            runs[kind].append(r)
            ctx.log(f'  {kind:7s}: sent {r["sent"]} at {r["rate"]:.0f} Hz, in the bag '
                    f'{r["in_bag"]} (complete and in order: {r["complete_in_order"]}); recorder '
                    f'CPU {r["cpu"]["recorder"]:.2f} s (load {os.getloadavg()[0]:.2f})')

    def lost(rs):
        a = np.array([100.0 * (r['sent'] - r['in_bag']) / r['sent'] for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))

    def cpu(rs):
        a = np.array([1e6 * (r['cpu']['recorder'] or 0.0) / r['sent'] for r in rs])
        return float(np.median(a)), float(np.percentile(a, 99))
    ok = all(r['complete_in_order'] for r in runs['lean'])
    rows = [
        Row('DDS recorder', f'5 kHz JointState, {count} messages: lost [% of sent]',
            *lost(runs['lean']), '%', 'default rclpy executor, no tuning',
            *lost(runs['default']), 'no drop', ok, samples=repeat,
            note='every message in the bag, in order' if ok else ''),
        Row('DDS recorder', 'recorder process CPU per message (start-up included)',
            *cpu(runs['lean']), 'us', 'default rclpy executor, no tuning', *cpu(runs['default']),
            '-', None, samples=repeat),
    ]
    lines = ['| run | sent | publish rate | recorded | in the bag, in order | recorder CPU '
             '[s] |', '|---|---|---|---|---|---|']
    for kind, rs in runs.items():
        for r in rs:
            c = r['cpu']['recorder'] or 0.0
            lines.append(f'| {kind} | {r["sent"]} | {r["rate"]:.0f} Hz | {r["recorded"]} | '
                         f'{r["in_bag"]}, {"yes" if r["complete_in_order"] else "no"} | '
                         f'{c:.2f} |')
    details = RECORDER_DETAILS.format(count=count, repeat=repeat, load0=load0, load1=_load(),
                                      table='\n'.join(lines))
    return Result(rows, details)


RECORDER_DETAILS = """
Method: a source process publishes sensor_msgs/JointState (3 joints, position[0] = i) on
/joint_states at 5 kHz on an absolute schedule (reliable, depth 100 as arm_sim's publishers),
{count} messages, once mcap_recorder has subscribed; the recorder (`topics: [joint_states]`)
is stopped with SIGINT after the source is done, and the bag is read back with this package's
reader: lost = sent minus messages in the bag; "in order" = position[0] is 0, 1, ..., N-1.
{repeat} run(s) of each, alternating. Load average at start / end: {load0} / {load1}.

{table}
"""

