"""The bound each numeric parameter's descriptor states is the bound the builders enforce.

For every double, double[] and int entry of PLANT_PARAMS and CONTROLLER_PARAMS with a low or
high, the ROS descriptor the nodes declare (nodes/parameters.descriptor: FloatingPointRange /
IntegerRange, inclusive ends) is read back, and build_plant / build_law are probed with the
descriptor's end value itself (must be accepted) and the next representable value outside it
(must be refused with a ParameterError): an open bound such as v_max > 0 is stated as
from_value = the next double above 0, so the probes sit exactly at the real rule. Arrays are
probed with every element at the probe value. The README's range column is the same rule
(param_reference renders Param.bounds_text, which the descriptor's text also carries).
"""
from __future__ import annotations

import math

import pytest

from tvsl_control.cli.param_reference import range_text
from tvsl_control.core.params import tables as P
from tvsl_control.core.sim.scenario import load_scenario
from tvsl_control.nodes.parameters import descriptor

S000, S001 = load_scenario('paper000'), load_scenario('paper001_dtsmc')

# A value at the descriptor's end can break a second rule that depends on other parameters;
# there the probe keeps the bound and changes the others so that only this bound decides:
#   sample_time = 1 s with DSMC needs 1 - h T > 0 (eq. 15): h = 0.5 1/s;
#   dsmc.band_max at its lowest needs T < T_max(band) of eq. (34): its own test below;
#   dsmc.p near 0 or 1 must also be p1/p2 with odd integers (DTSMC): its own test below.
CONTEXT = {('sample_time', 'high', 'dtsmc'): {'dsmc.h': [0.5] * 3},
           ('sample_time', 'high', 'dlsmc'): {'dsmc.h': [0.5] * 3}}
OWN_TEST = {('dsmc.band_max', 'low'), ('dsmc.p', 'low'), ('dsmc.p', 'high')}


def bases(table, name):
    """(label, parameters, joints) the entry is probed under: each law that uses it."""
    if table is P.PLANT_PARAMS:
        return [('paper000', dict(S000.plant), 2), ('paper001', dict(S001.plant), 3)]
    out = []
    if not name.startswith('dsmc.'):
        out.append(('tvsl', dict(S000.controller), 2))
        out.append(('tvsl_discrete', dict(S000.controller, law='tvsl_discrete'), 2))
    if not name.startswith('tvsl.'):
        out.append(('dtsmc', dict(S001.controller), 3))
        out.append(('dlsmc', dict(S001.controller, law='dlsmc'), 3))
    return out


def refused(table, params) -> bool:
    try:
        if table is P.PLANT_PARAMS:
            P.build_plant(params)
        else:
            P.build_law(params)
    except P.ParameterError:
        return True
    return False


def as_value(p, x, n: int):
    if p.kind == 'int':
        return int(x)
    if p.kind == 'double':
        return float(x)
    return [float(x)] * (n * n if p.name == 'dsmc.delta_d' else n)


def stated_ends(p):
    """(side, inclusive end, next value outside) from the descriptor the node declares."""
    d = descriptor(p)
    out = []
    if p.kind == 'int':
        (r,) = d.integer_range
        if p.low is not None:
            out.append(('low', r.from_value, r.from_value - 1))
        if p.high is not None:
            out.append(('high', r.to_value, r.to_value + 1))
    else:
        (r,) = d.floating_point_range
        if p.low is not None:
            out.append(('low', r.from_value, math.nextafter(r.from_value, -math.inf)))
        if p.high is not None:
            out.append(('high', r.to_value, math.nextafter(r.to_value, math.inf)))
    return out


NUMERIC = [(table, p) for table in (P.PLANT_PARAMS, P.CONTROLLER_PARAMS) for p in table
           if p.kind in ('double', 'double[]', 'int') and (p.low is not None or p.high is not None)]


@pytest.mark.parametrize('table,p', NUMERIC, ids=[p.name for _, p in NUMERIC])
def test_descriptor_bound_is_the_builders_bound(table, p):
    ends = stated_ends(p)
    assert ends
    for side, end, outside in ends:
        bound = p.low if side == 'low' else p.high
        is_open = p.low_open if side == 'low' else p.high_open
        # the descriptor's inclusive end is the bound itself, or the next double inside it
        assert end == (math.nextafter(bound, math.inf if side == 'low' else -math.inf)
                       if is_open else bound), (side, end)
        if is_open:
            assert p.bounds_text() in descriptor(p).description  # strictness in words too
        if (p.name, side) in OWN_TEST:
            continue
        for label, base, n in bases(table, p.name):
            base = {**base, **CONTEXT.get((p.name, side, label), {})}
            assert not refused(table, {**base, p.name: as_value(p, end, n)}), (label, side, end)
            assert refused(table, {**base, p.name: as_value(p, outside, n)}), (label, side,
                                                                               outside)


def test_open_bounds_are_the_ones_the_laws_refuse_at_zero():
    """The entries issue 15 named, and the others the builders refuse at 0 (effort limits,
    band_max): stated as > 0 in the descriptor, the README and the error."""
    for table, name in ((P.CONTROLLER_PARAMS, 'dsmc.lambda'), (P.CONTROLLER_PARAMS, 'dsmc.h'),
                        (P.CONTROLLER_PARAMS, 'tvsl.v_max'), (P.CONTROLLER_PARAMS, 'tvsl.a_max'),
                        (P.CONTROLLER_PARAMS, 'tvsl.c_f'), (P.CONTROLLER_PARAMS, 'dsmc.band_max'),
                        (P.CONTROLLER_PARAMS, 'effort_limits'), (P.PLANT_PARAMS, 'effort_limits')):
        p = next(q for q in table if q.name == name)
        assert range_text(p) == '> 0' and p.low_open, name
        assert descriptor(p).floating_point_range[0].from_value == 5e-324, name
        with pytest.raises(P.ParameterError, match=r'must be > 0'):
            p.check([1.0, 0.0])


def test_band_max_is_positive_and_otherwise_bounded_by_eq_34():
    """dsmc.band_max > 0: 0 refused; a positive band is refused only through T < T_max(band)
    of eq. (34), which grows with the band (a wide band at T = 2 ms is accepted)."""
    base = dict(S001.controller)
    assert refused(P.CONTROLLER_PARAMS, {**base, 'dsmc.band_max': [0.0] * 3})
    assert refused(P.CONTROLLER_PARAMS, {**base, 'dsmc.band_max': [-5e-324] * 3})
    assert not refused(P.CONTROLLER_PARAMS, {**base, 'dsmc.band_max': [10.0] * 3})
    with pytest.raises(P.ParameterError, match='T_max'):
        P.build_law({**base, 'dsmc.band_max': [5e-324] * 3})


def test_terminal_power_is_open_0_1_and_odd_over_odd():
    """dsmc.p in (0, 1): 0 and 1 refused under both DSMC laws; inside, DTSMC also needs
    p1/p2 with odd integers, p2 <= 99 (1/99 and 97/99 next to the ends are accepted, 0.5 is
    not)."""
    for law in ('dtsmc', 'dlsmc'):
        base = dict(S001.controller, law=law)
        for x in (0.0, 1.0, -5e-324, math.nextafter(1.0, 2.0)):
            assert refused(P.CONTROLLER_PARAMS, {**base, 'dsmc.p': x}), (law, x)
        for x in (1 / 99, 97 / 99, 0.6):
            assert not refused(P.CONTROLLER_PARAMS, {**base, 'dsmc.p': x}), (law, x)
    assert refused(P.CONTROLLER_PARAMS, {**dict(S001.controller), 'dsmc.p': 0.5})
