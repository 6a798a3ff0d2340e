"""The wire layouts (tvsl_control/wire) held to rclpy.serialization, once for every user of them
(the nodes' codecs, the bag writers, the bag reader's column decoder).

rclpy leaves CDR padding bytes undefined (whatever was in its buffer) and may hand back a
buffer longer than the message, so "the same bytes" is checked on every byte a layout
defines (counts, strings, stamps, numbers: the template's check offsets and field bytes), with
our padding zero; values are compared as raw float64 bits, so NaN payloads and -0.0 count.
"""
from __future__ import annotations

import math
import random
import struct
from array import array

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tvsl_control.nodes import codecs
from tvsl_control.wire import DecodeError, clock, float64_multi_array as fma, joint_state as js
from tvsl_control.wire.cdr import BATCH

NAN_PAYLOAD = struct.unpack('<d', struct.pack('<Q', 0x7ff8_0000_dead_beef))[0]
SPECIAL = [math.nan, NAN_PAYLOAD, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308]


def bits(values) -> bytes:
    return array('d', list(values)).tobytes()


def joint_state(stamp=(0, 0), frame='', names=(), pos=(), vel=(), eff=()) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame
    m.name = list(names)
    m.position, m.velocity, m.effort = list(pos), list(vel), list(eff)
    return m


def edge_cases() -> list[JointState]:
    three = ['joint1', 'joint2', 'joint3']
    out = [
        joint_state(),                                              # nothing at all
        joint_state((1, 2), 'base', three, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]),  # empty effort
        joint_state((3, 4), '', three, [], [], []),                 # names, no values
        joint_state((5, 6), '', [], [1.0], [], [2.0]),              # values, no names
        joint_state((-2**31, 999_999_999), 'f', three, [1.0] * 3, [2.0] * 3, [3.0] * 3),
        joint_state((2**31 - 1, 0), 'x' * 1001, ['n' * 5000, ''], [0.5, 0.25]),  # long strings
        joint_state((7, 8), 'wrist_ä', ['Gelenk_ä', '关节二', 'j\u00e9', '🦾'], [1.0, 2.0, 3.0, 4.0]),
        joint_state((9, 10), 'w', ['a', 'b'], SPECIAL[:2], SPECIAL[2:4], SPECIAL[4:6]),
        joint_state((11, 12), '', [f'j{i}' for i in range(64)], np.linspace(-1, 1, 64),
                    np.arange(64.0), SPECIAL * 9 + [0.0]),          # many joints
    ]
    rng = random.Random(7)
    for _ in range(300):  # every alignment of strings and arrays
        out.append(joint_state(
            (rng.randrange(-2**31, 2**31), rng.randrange(0, 10**9)),
            ''.join(rng.choice('abé_') for _ in range(rng.randrange(0, 9))),
            [''.join(rng.choice('jé_1') for _ in range(rng.randrange(0, 9)))
             for _ in range(rng.randrange(0, 5))],
            *[[rng.choice([rng.uniform(-1e3, 1e3)] * 3 + SPECIAL) for _ in range(rng.randrange(5))]
              for _ in range(3)]))
    return out


def defined_bytes(raw: bytes, template) -> set:
    """Offsets of `raw` its layout defines: the template's check offsets and field bytes."""
    lay = template(raw)
    at = set(lay.check)
    for off, dtype, n in lay.fields.values():
        at.update(range(off, off + np.dtype(dtype).itemsize * (1 if n is None else n)))
    return at


def same_defined_bytes(ours: bytes, theirs: bytes, template) -> None:
    """Every byte of `ours` equals rclpy's where the layout defines it; padding is zero."""
    assert len(theirs) >= len(ours)
    at = defined_bytes(ours, template)
    assert at == defined_bytes(theirs[:len(ours)], template)
    for p in range(len(ours)):
        if p in at:
            assert ours[p] == theirs[p], p
        else:
            assert ours[p] == 0, p


def assert_same_joint_state(v, m: JointState) -> None:
    assert (v.header.stamp.sec, v.header.stamp.nanosec) == (m.header.stamp.sec,
                                                            m.header.stamp.nanosec)
    assert v.header.frame_id == m.header.frame_id and list(v.name) == list(m.name)
    for f in ('position', 'velocity', 'effort'):
        assert bits(getattr(v, f)) == bits(getattr(m, f)), f


def test_joint_state_encode_and_decode_one_against_rclpy():
    enc = js.Encoder()
    for m in edge_cases():
        ours = enc.encode_msg(m)
        theirs = serialize_message(m)
        same_defined_bytes(ours, theirs, js.template)
        assert_same_joint_state(deserialize_message(ours, JointState), m)  # rclpy reads ours
        assert_same_joint_state(js.decode(theirs), m)                      # we read rclpy's
        stamp_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        offline = js.encode(stamp_ns, m.name, m.position, m.velocity, m.effort,
                            m.header.frame_id)
        assert offline == ours  # the bag writers' bytes are the nodes' bytes


def test_joint_state_names_cache_reads_what_rclpy_wrote():
    """One NameCache across a stream whose names, frame_id (so the names' offset) and lengths
    change from message to message, each layout twice in a row (the second read from the
    cache) and a same-names message cut short after its names: every one as rclpy reads it."""
    cache = js.NameCache()
    cases = edge_cases()
    rng = random.Random(3)
    order = [m for m in rng.sample(cases, len(cases)) for _ in range(2)]
    for m in order:
        theirs = serialize_message(m)
        v = js.decode(theirs, names=cache)
        assert_same_joint_state(v, m)
        assert cache.last is not None and cache.last[2] == tuple(m.name)
    many = cases[8]
    js.decode(serialize_message(many), names=cache)
    cut = serialize_message(many)[:cache.last[0] + len(cache.last[1]) + 2]
    with pytest.raises(DecodeError):
        js.decode(cut, names=cache)  # the names match the cache; the arrays are cut off
    other = joint_state((1, 1), '', [f'k{i}' for i in range(64)], [0.0] * 64)
    assert list(js.decode(serialize_message(other), names=cache).name) == list(other.name)


def test_joint_state_column_decoder_against_rclpy():
    """Messages of many layouts in one buffer (as in a bag chunk): every one decoded at its
    place, grouped by layout, values bit for bit -- past one gather batch for the big group."""
    cases = edge_cases()
    common = joint_state((1, 0), '', ['joint1', 'joint2'], [1.0, 2.0], [3.0, 4.0], [])
    msgs = cases + [common] * (BATCH + 10) + cases[::-1]
    for i, m in enumerate(msgs[len(cases):len(cases) + BATCH + 10]):
        msgs[len(cases) + i] = joint_state((i, 7), '', ['joint1', 'joint2'],
                                           [float(i), -float(i)], [math.nan, 0.5], [])
    raws = [serialize_message(m) for m in msgs]
    pos = np.cumsum([0] + [len(r) for r in raws[:-1]]).astype(np.int64) + 3  # unaligned start
    u8 = np.frombuffer(b'xyz' + b''.join(raws), dtype=np.uint8)
    lens = np.array([len(r) for r in raws], dtype=np.int64)
    # the lengths of rclpy's buffers, trailing bytes and all, as a bag records them
    groups = js.decode_column(u8, pos, lens)
    assert sorted(np.concatenate([g.rows for g in groups]).tolist()) == list(range(len(msgs)))
    for g in groups:
        for k, row in enumerate(g.rows.tolist()):
            m = msgs[row]
            assert g.layout.meta['names'] == tuple(m.name)
            assert g.layout.meta['frame_id'] == m.header.frame_id
            assert (int(g.values['sec'][k]), int(g.values['nsec'][k])) == (
                m.header.stamp.sec, m.header.stamp.nanosec)
            for f in ('position', 'velocity', 'effort'):
                assert g.values[f][k].tobytes() == bits(getattr(m, f)), (row, f)


def test_float64_multi_array_against_rclpy():
    enc = fma.Encoder()
    cases = [[], [1.0], SPECIAL, list(np.linspace(-5, 5, 1000))]
    for data in cases:
        for offset in (0, 3):
            f = Float64MultiArray(data=data)
            f.layout.data_offset = offset
            ours, theirs = enc.encode_msg(f), serialize_message(f)
            same_defined_bytes(ours, theirs, fma.template)
            back = deserialize_message(ours, Float64MultiArray)
            assert bits(back.data) == bits(data) and back.layout.data_offset == offset
            v = fma.decode(theirs)
            assert bits(v.data) == bits(data) and v._offset == offset
        assert fma.encode(data) == enc.encode_msg(Float64MultiArray(data=data))
    # a layout.dim: not the one-message fast path (DecodeError), the column decoder reads it
    f = Float64MultiArray(data=[1.0, 2.0])
    f.layout.dim = [MultiArrayDimension(label='row é', size=2, stride=2)]
    with pytest.raises(DecodeError):
        fma.decode(serialize_message(f))
    raw = serialize_message(f)
    (g,) = fma.decode_column(np.frombuffer(raw, np.uint8), np.array([0]), np.array([len(raw)]))
    assert g.layout.meta['dims'] == (('row é', 2, 2),) and g.values['data'].tolist() == [[1.0, 2.0]]


def test_clock_against_rclpy():
    for sec, nsec in ((0, 0), (-2**31, 999_999_999), (2**31 - 1, 1)):
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, nsec
        ours, theirs = clock.Encoder().encode_msg(c), serialize_message(c)
        same_defined_bytes(ours, theirs, clock.template)
        assert deserialize_message(ours, Clock) == c
        v = clock.decode(theirs)
        assert (v.clock.sec, v.clock.nanosec) == (sec, nsec)
        assert clock.encode(sec * 1_000_000_000 + nsec) == ours


def test_bad_bytes_are_a_decode_error_or_rclpys_own():
    good = serialize_message(edge_cases()[1])
    for cut in (good[:3], good[:len(good) // 2], b'\x01\x00' + good[2:]):  # short, cut, BE
        with pytest.raises(DecodeError):
            js.decode(cut)
    bad_utf8 = js.encode(0, ['\xff'], [1.0]).replace('ÿ'.encode(), b'\xff\xfe')
    with pytest.raises(DecodeError):
        js.decode(bad_utf8)
    with pytest.raises(Exception):  # the nodes' decoder hands it to rclpy: rclpy's own error
        codecs.decoders().joint_state(good[:len(good) // 2])


def test_node_codecs_give_rclpy_types_and_fall_back_where_no_fast_layout():
    dec, enc = codecs.decoders(), codecs.encoders()
    m = edge_cases()[6]
    v = dec.joint_state(serialize_message(m))
    assert isinstance(v, codecs.JointStateView) and isinstance(v.header.stamp, Time)
    assert_same_joint_state(v, m)
    c = Clock()
    c.clock.sec = 5
    assert dec.clock(serialize_message(c)) == c  # a real Clock, as rclpy's time source wants
    f = Float64MultiArray(data=[1.0])
    f.layout.dim = [MultiArrayDimension(label='x', size=1, stride=1)]
    assert dec.float64_array(serialize_message(f)) == f       # through rclpy
    assert deserialize_message(enc.float64_array(f), Float64MultiArray) == f
    # a NUL inside a name: our layout would not read back as sent, so it is not proven and
    # rclpy serializes it (which cuts the name at the NUL: what any rclpy node would send)
    nul = joint_state(names=['a\x00b'], pos=[1.0])
    assert deserialize_message(enc.joint_state(nul), JointState).name == ['a']
