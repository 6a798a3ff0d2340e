r"""A TVSL motion that starts while the arm moves (a new target set live): beyond paper 000.

Paper 000 starts every line at rest (eq. 2: de(0) = 0, so s(0) = 0 with c(0) = 0). A new target
set while the arm moves meets it with de(0) != 0: a line starting at c = 0 would begin off the
state, with a reaching phase the design promised away, and the state may need more than a_max
to be brought onto it.

The way taken here: find the designed motion of section 3 that *passes through* the present
state, and join it there. Per joint, with e = q - q_d and de the present error and its rate,

    the state lies on the rotating line c(t) = A t at the time t_s where A t_s = c_0 = -de / e,

which needs 0 < c_0 < c_f (the arm moves towards the target, slower than the final line would).
On line (7) the motion at t_s is e(t_s) = e0' exp(-A t_s^2 / 2), so the state belongs to the
motion of the virtual start e0' = e exp(c_0^2 / 2A). Its rate A must be the one section 3 designs
for e0' (the largest that meets v_max and a_max over the whole virtual motion, so over the part
that is left too): A = A_opt(e exp(c_0^2 / 2A)), a fixed point. A_opt falls as |e0'| grows and
e0' falls as A grows, so from A_rest = A_opt(e) the iteration A <- A_opt(e exp(c_0^2 / 2A))
decreases monotonically to the largest fixed point; the motion then runs on from t_s with s = 0
at once, within both limits, and its ITAE from the switch is that of the virtual motion from t_s.

Where no such motion exists -- the arm moves away from the target (c_0 <= 0), faster than the
final line (c_0 >= c_f), or no fixed point (the state is too fast for a_max: the iteration falls
below 1e-6 A_rest) -- the line starts as paper 000's from rest at e (t_s = 0): s(0) = de != 0 and
the law steers onto the line (the discrete TVSL at its steer_rate, law (5) through its switching
term), and the limits are not promised for that reaching.
"""
from __future__ import annotations

import math

from .tvsl_lines import LineDesign, design_line

MAX_ITERATIONS = 500
#: [s] a join this early is a start at rest: a simulator's or a drive's "rest" velocity is a
#: rounding residue (1e-17 rad/s), which puts t_s near 1e-17 s, and a start at rest keeps
#: what only it has (the torque-feasible rates, core/design/torque.py)
AT_REST_JOIN = 1e-9


def design_through(e: float, de: float, v_max: float, a_max: float,
                   c_f: float) -> tuple[LineDesign, float]:
    """(design, t_s): the section-3 line whose motion passes through (e, de) at t = t_s [s].

    Parameters
    ----------
    e, de : float
        The present error [rad] (nonzero) and its rate [rad/s].
    v_max, a_max, c_f : float
        As `design.design_line` [rad/s, rad/s^2, 1/s].

    Returns
    -------
    (LineDesign, float)
        The design of the virtual start (its ``e0`` is e0' of the module docstring) and t_s;
        t_s = 0 and the design from rest at e where no motion passes through the state, or
        where it would join it less than AT_REST_JOIN after its start.
    """
    rest = design_line(e, v_max, a_max, c_f)
    c0 = -de / e
    if not (0.0 < c0 < c_f) or math.isinf(rest.A) or c0 < AT_REST_JOIN * rest.A:
        return rest, 0.0  # (the last: t_s < AT_REST_JOIN, A -> A_rest as c0 -> 0)
    A = rest.A
    d = rest
    for _ in range(MAX_ITERATIONS):
        d = design_line(e * math.exp(c0 * c0 / (2.0 * A)), v_max, a_max, c_f)
        if abs(d.A - A) <= 1e-13 * A:
            break
        A = d.A
        if A < 1e-6 * rest.A:
            return rest, 0.0
    else:
        return rest, 0.0
    t_s = c0 / d.A
    return d, t_s
