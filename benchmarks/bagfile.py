"""A long pipeline bag, made quickly: what the recorder would write for a 1 kHz run.

Four topics, as ``mcap_recorder`` records the node pipeline: ``/joint_states``,
``/smc_controller/reference``, ``/smc_controller/sliding`` (sensor_msgs/JointState, 3 joints)
and ``/effort_controller/commands`` (std_msgs/Float64MultiArray), one of each per period.
The values are smooth synthetic signals (a tracked sinusoid with a small error); the bytes
are exactly what :mod:`tvsl_control.wire` encodes (checked on a sample of messages), the
container is :class:`tvsl_control.bag.writer.BagWriter`'s. Encoding message by message
through tvsl_control.wire would take longer than the benchmark itself, so each stream is encoded once
as a template and the numbers are written into copies of it with numpy.

``write_pipeline_bag(..., container='zstd')`` writes the same messages with the mcap library's
own writer (``mcap.writer.Writer``) the way ``ros2 bag record -s mcap`` does: zstd chunks of
768 KiB uncompressed (``mcap::McapWriterOptions`` defaults, which rosbag2's MCAP storage uses),
message indexes and the summary, plus rosbag2's ``metadata.yaml`` beside the file.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tvsl_control.wire import float64_multi_array, joint_state
from tvsl_control.bag.from_run import COMMANDS, REFERENCE, SLIDING, STATES
from tvsl_control.bag import definitions, metadata
from tvsl_control.bag.writer import DEFAULT_CHUNK_SIZE, BagWriter

NAMES = ('joint1', 'joint2', 'joint3')
_BLOCK = 20000


def _offsets(template: bytes, markers) -> list[int]:
    out = []
    for m in markers:
        raw = np.asarray(m, dtype='<f8').tobytes()
        k = template.find(raw)
        if k < 0 or template.find(raw, k + 1) >= 0:
            raise AssertionError('marker not unique in the template')
        out.append(k)
    return out


class _JointStateStream:
    """CDR of JointState messages with 3 names and 3 (or 0) values per array."""

    def __init__(self, arrays: int):
        self.arrays = arrays
        marks = [[1.25 + 10 * a, 2.25 + 10 * a, 3.25 + 10 * a] for a in range(arrays)]
        pads = marks + [[]] * (3 - arrays)
        self.template = joint_state.encode(0, NAMES, *pads)
        self.offsets = _offsets(self.template, marks)

    def encode(self, stamp_ns: np.ndarray, values: list[np.ndarray]) -> np.ndarray:
        m = len(stamp_ns)
        buf = np.tile(np.frombuffer(self.template, np.uint8), (m, 1))
        sec, nsec = np.divmod(stamp_ns, 1_000_000_000)
        buf[:, 4:8] = sec.astype('<i4').view(np.uint8).reshape(m, 4)
        buf[:, 8:12] = nsec.astype('<u4').view(np.uint8).reshape(m, 4)
        for off, v in zip(self.offsets, values):
            buf[:, off:off + 24] = np.ascontiguousarray(v, dtype='<f8').view(np.uint8).reshape(m, 24)
        return buf


class _CommandStream:
    def __init__(self):
        self.template = float64_multi_array.encode([1.25, 2.25, 3.25])
        self.offset = _offsets(self.template, [[1.25, 2.25, 3.25]])[0]

    def encode(self, u: np.ndarray) -> np.ndarray:
        m = len(u)
        buf = np.tile(np.frombuffer(self.template, np.uint8), (m, 1))
        buf[:, self.offset:self.offset + 24] = np.ascontiguousarray(u, '<f8').view(
            np.uint8).reshape(m, 24)
        return buf


class _ZstdBag:
    """A bag directory written by ``mcap.writer.Writer`` itself with zstd chunks (what
    rosbag2's MCAP storage writes with its default options), with BagWriter's interface
    (add_topic, write, a context manager) so the generators below feed either. Only the
    metadata.yaml beside it comes from this package (rosbag2 writes one too)."""

    def __init__(self, directory):
        from pathlib import Path

        from mcap.writer import CompressionType, Writer
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        for old in self.directory.glob('*.mcap'):
            old.unlink()
        self.relative_file = f'{self.directory.name}_0.mcap'
        self._stream = open(self.directory / self.relative_file, 'wb')
        # the C++ writer's DefaultChunkSize (1024 * 768); CompressionLevel::Default is zstd
        # level 1 there, the Python writer compresses at zstandard's default (3): the reader
        # decompresses both at the same speed, the file is a little smaller here
        self._mcap = Writer(self._stream, chunk_size=DEFAULT_CHUNK_SIZE,
                            compression=CompressionType.ZSTD)
        self._mcap.start(profile='ros2', library='rosbag2 (mcap python writer)')
        self._topics: dict = {}
        self._schemas: dict = {}
        self._start = self._end = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.finish()

    def add_topic(self, name: str, type_name: str) -> None:
        if type_name not in self._schemas:
            encoding, text = definitions.message_definition(type_name)
            self._schemas[type_name] = self._mcap.register_schema(type_name, encoding,
                                                                  text.encode())
        digest = definitions.type_description_hash(type_name)
        channel = self._mcap.register_channel(
            name, 'cdr', self._schemas[type_name],
            {'offered_qos_profiles': metadata.qos_profiles_yaml([]), 'topic_type_hash': digest})
        self._topics[name] = {'name': name, 'type': type_name, 'channel': channel,
                              'type_description_hash': digest, 'count': 0}

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        t = self._topics[topic]
        t['count'] += 1
        self._mcap.add_message(t['channel'], log_time_ns, data, log_time_ns, t['count'])
        if self._start is None:
            self._start = log_time_ns
        self._end = log_time_ns

    def finish(self) -> None:
        topics = [{'name': t['name'], 'type': t['type'], 'serialization_format': 'cdr',
                   'offered_qos_profiles': [], 'type_description_hash':
                   t['type_description_hash'], 'message_count': t['count']}
                  for t in self._topics.values()]
        info = metadata.build_metadata(relative_file=self.relative_file, topics=topics,
                                       start_ns=self._start, end_ns=self._end)
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': metadata.dump_yaml(info)})
        self._mcap.finish()
        self._stream.close()
        metadata.write_metadata(self.directory, info)


def _container(directory, container: str):
    if container == 'bagwriter':
        return BagWriter(directory, overwrite=True)
    if container == 'zstd':
        return _ZstdBag(directory)
    raise ValueError(f"container must be 'bagwriter' or 'zstd', not {container!r}")


def _signals(k: np.ndarray, T: float):
    t = k * T
    w = np.array([1.0, 1.0, 1.0])
    amp = np.array([1.0, 1.0, 0.2])
    q_d = amp * np.sin(np.outer(t, w))
    dq_d = amp * w * np.cos(np.outer(t, w))
    err = 1e-3 * np.sin(np.outer(t, [7.0, 5.0, 3.0]))
    q, dq = q_d + err, dq_d + 1e-3 * np.cos(np.outer(t, [7.0, 5.0, 3.0]))
    u = 10.0 * np.cos(np.outer(t, [1.0, 1.3, 0.7])) + np.array([0.0, 0.0, -4.9])
    s = (dq - dq_d) + 3.0 * (q - q_d)
    return q, dq, q_d, dq_d, s, u


def write_pipeline_bag(directory, *, duration: float = 3600.0, rate: float = 1000.0,
                       check: int = 50, container: str = 'bagwriter') -> int:
    """Write the bag (see the module docstring); returns the number of messages.
    `container`: 'bagwriter' (the package's BagWriter, uncompressed chunks) or 'zstd' (the
    mcap library's writer with rosbag2's default zstd chunks).

    `check` messages of each stream are re-encoded with tvsl_control.wire and compared byte for byte.
    """
    T = 1.0 / rate
    N = int(round(duration * rate))
    js = _JointStateStream(3)
    ref = _JointStateStream(2)
    cmd = _CommandStream()
    start_ns = 1_000_000_000
    count = 0
    rng = np.random.default_rng(0)
    sample = set(rng.integers(0, N, check).tolist()) if check else set()
    with _container(directory, container) as bag:
        bag.add_topic(STATES, 'sensor_msgs/msg/JointState')
        bag.add_topic(COMMANDS, 'std_msgs/msg/Float64MultiArray')
        bag.add_topic(REFERENCE, 'sensor_msgs/msg/JointState')
        bag.add_topic(SLIDING, 'sensor_msgs/msg/JointState')
        write = bag.write
        for b0 in range(0, N, _BLOCK):
            k = np.arange(b0, min(N, b0 + _BLOCK))
            q, dq, q_d, dq_d, s, u = _signals(k, T)
            stamp = np.round(k * (T * 1e9)).astype(np.int64)
            applied = np.vstack([u[:1] * 0.0 if b0 == 0 else _signals(k[:1] - 1, T)[5], u[:-1]])
            lam = np.broadcast_to([3.0, 3.0, 3.0], s.shape)
            gain = 5.0 + np.abs(s)
            rows = {STATES: js.encode(stamp, [q, dq, applied]),
                    REFERENCE: ref.encode(stamp, [q_d, dq_d]),
                    SLIDING: js.encode(stamp, [s, lam, gain]),
                    COMMANDS: cmd.encode(u)}
            for j in sample.intersection(range(int(k[0]), int(k[-1]) + 1)):
                i = j - int(k[0])
                want = {STATES: joint_state.encode(stamp[i], NAMES, q[i], dq[i], applied[i]),
                        REFERENCE: joint_state.encode(stamp[i], NAMES, q_d[i], dq_d[i]),
                        SLIDING: joint_state.encode(stamp[i], NAMES, s[i], lam[i], gain[i]),
                        COMMANDS: float64_multi_array.encode(u[i])}
                for topic, raw in want.items():
                    if rows[topic][i].tobytes() != raw:
                        raise AssertionError(f'template encoding differs from tvsl_control.wire on {topic}')
            states, refs, slid, cmds = (rows[STATES], rows[REFERENCE], rows[SLIDING],
                                        rows[COMMANDS])
            for i in range(len(k)):
                log = start_ns + int(stamp[i])
                write(STATES, states[i].tobytes(), log)
                write(REFERENCE, refs[i].tobytes(), log)
                write(SLIDING, slid[i].tobytes(), log)
                write(COMMANDS, cmds[i].tobytes(), log + 1000)
            count += 4 * len(k)
    return count


def bag_size(directory) -> int:
    from pathlib import Path
    return sum(p.stat().st_size for p in Path(directory).glob('*.mcap'))




# ---------------------------------------------------------------- bags of several motions

MOTION = '/smc_controller/motion'


@dataclass(frozen=True)
class MotionSpec:
    """One set-point motion of `write_motions_bag`: `samples` states at 1/rate from stamp
    `start_ns` (a restart begins again at a lower stamp), from e(0) = `e0` to `target`."""

    start_ns: int
    samples: int
    e0: tuple
    target: tuple


def _motion_signals(k: np.ndarray, T: float, spec: MotionSpec):
    """Signals of a set-point motion at its samples k (0 = t = 0): q_d constant, e decaying
    with a small ripple (so the peaks are not at t = 0 alone), torque from e and de."""
    t = (k * T)[:, None]
    e0 = np.asarray(spec.e0, float)
    e = e0 * np.exp(-2.0 * t) * (1.0 + 0.02 * np.sin(9.0 * t))
    de = e0 * np.exp(-2.0 * t) * (-2.0 * (1.0 + 0.02 * np.sin(9.0 * t)) + 0.18 * np.cos(9.0 * t))
    q_d = np.broadcast_to(np.asarray(spec.target, float), e.shape)
    u = -20.0 * e - 3.0 * de + 0.5 * np.sin(40.0 * t)
    return q_d + e, de, q_d, np.zeros_like(e), u


def write_motions_bag(directory, motions, *, rate: float = 1000.0, motion_topic: bool = True,
                      log_start_ns: int = 1_000_000_000) -> int:
    """A pipeline bag (the four topics of `write_pipeline_bag`, 3 joints) holding `motions`
    one after the other, and, with `motion_topic`, one /smc_controller/motion message per
    motion start as smc_controller publishes it (logged just before its reference). Log
    times advance by 1/rate per state across all motions (a restart goes back in stamps
    only). Returns the number of messages."""
    T = 1.0 / rate
    T_ns = int(round(T * 1e9))
    js, ref, cmd = _JointStateStream(3), _JointStateStream(2), _CommandStream()
    count = 0
    log0 = log_start_ns
    with BagWriter(directory, overwrite=True) as bag:
        bag.add_topic(STATES, 'sensor_msgs/msg/JointState')
        bag.add_topic(COMMANDS, 'std_msgs/msg/Float64MultiArray')
        bag.add_topic(REFERENCE, 'sensor_msgs/msg/JointState')
        bag.add_topic(SLIDING, 'sensor_msgs/msg/JointState')
        if motion_topic:
            bag.add_topic(MOTION, 'sensor_msgs/msg/JointState')
        write = bag.write
        for spec in motions:
            prev_u = np.zeros(3)
            for b0 in range(0, spec.samples, _BLOCK):
                k = np.arange(b0, min(spec.samples, b0 + _BLOCK))
                q, dq, q_d, dq_d, u = _motion_signals(k, T, spec)
                stamp = spec.start_ns + k * T_ns
                applied = np.vstack([prev_u[None], u[:-1]])
                prev_u = u[-1]
                s = dq - dq_d + 3.0 * (q - q_d)
                lam = np.broadcast_to([3.0, 3.0, 3.0], s.shape)
                rows = (js.encode(stamp, [q, dq, applied]), ref.encode(stamp, [q_d, dq_d]),
                        js.encode(stamp, [s, lam, 5.0 + np.abs(s)]), cmd.encode(u))
                if b0 == 0 and motion_topic:
                    e0 = q[0] - q_d[0]
                    write(MOTION, joint_state.encode(int(stamp[0]), NAMES, e0, dq[0] - dq_d[0]),
                          log0)
                states, refs, slid, cmds = rows
                for i in range(len(k)):
                    log = log0 + int(k[i]) * T_ns
                    write(STATES, states[i].tobytes(), log)
                    write(REFERENCE, refs[i].tobytes(), log)
                    write(SLIDING, slid[i].tobytes(), log)
                    write(COMMANDS, cmds[i].tobytes(), log + 1000)
                count += 4 * len(k)
            count += int(motion_topic)
            log0 += spec.samples * T_ns
    return count


__all__ = ['write_pipeline_bag', 'write_motions_bag', 'MotionSpec', 'bag_size', 'NAMES']
