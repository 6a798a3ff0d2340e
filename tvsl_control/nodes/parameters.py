"""ROS parameters of the nodes, declared from the core tables (`PLANT_PARAMS`, `CONTROLLER_PARAMS`).

One :class:`NodeParameters` per node does four things:

* **declares** every entry of the table with a ``ParameterDescriptor``: its type, the description
  with the unit, a ``FloatingPointRange`` / ``IntegerRange`` where the table gives ``low`` / ``high``
  (rclpy checks ranges of scalars only; for double arrays the range is checked here, element by
  element), and ``read_only=True`` where the table says a live change is not safe;
* **reads start-up values** (``--params-file``, ``-p``) itself, before declaring, so that a file
  with an unknown parameter name (a typo) or a bad value is refused with a one-line
  :class:`~tvsl_control.core.params.tables.ParameterError` naming it -- the node's ``main`` turns that
  into exit code 2, not a traceback;
* **coerces** what ``ros2 param set`` sends: it sends ``1`` as an INTEGER, ``[1, 2]`` as an
  INTEGER_ARRAY, ``[0.3, 1]`` as a STRING (mixed YAML list) and ``[]`` as an empty BOOL_ARRAY.
  A pre-set-parameters callback (``Node.add_pre_set_parameters_callback``, rclpy >= 7) rewrites
  those into the declared type: INTEGER -> DOUBLE, INTEGER_ARRAY / a YAML list of numbers ->
  DOUBLE_ARRAY, a single number -> a one-element DOUBLE_ARRAY (the laws broadcast it to every
  joint), an empty array of any type -> the declared array type, an integral DOUBLE -> INTEGER;
* **validates** a change in an on-set callback without side effects: the merged parameters are
  handed to the node's ``validate`` (which builds a candidate with the core builders); a
  ``ValueError`` refuses the change with ``SetParametersResult(successful=False, reason=<its
  message>)``, so the running value stays. Accepted changes reach the node's ``apply`` through
  the post-set callback (the place rclpy intends for side effects).
"""
from __future__ import annotations

import array
import contextlib
import difflib
import math
import sys

import yaml
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.parameter import Parameter

from ..core.params.spec import Param, ParameterError
from .params_files import missing_section_warnings, wildcard_only_names

Type = Parameter.Type

ROS_TYPE = {
    'double': Type.DOUBLE,
    'double[]': Type.DOUBLE_ARRAY,
    'string': Type.STRING,
    'string[]': Type.STRING_ARRAY,
    'bool': Type.BOOL,
    'int': Type.INTEGER,
    'int[]': Type.INTEGER_ARRAY,
}

#: [s] the longest a node's DDS teardown (destroy_node, rclpy.shutdown) may take once its work
#: is done and its outputs are finished: then it prints its threads' stacks and exits 1.
TEARDOWN_TIMEOUT = 10.0

#: Parameters every rclpy node may receive that are not ours (left alone).
FOREIGN_NAMES = frozenset({'use_sim_time', 'start_type_description_service'})
FOREIGN_PREFIXES = ('qos_overrides.',)

_ARRAYS = (Type.BYTE_ARRAY, Type.BOOL_ARRAY, Type.INTEGER_ARRAY, Type.DOUBLE_ARRAY,
           Type.STRING_ARRAY)
_INT64 = 2**63 - 1


def is_foreign(name: str) -> bool:
    """True for rclpy's own parameters (use_sim_time, qos_overrides.*, ...)."""
    return name in FOREIGN_NAMES or name.startswith(FOREIGN_PREFIXES)


def descriptor(p: Param) -> ParameterDescriptor:
    """The ParameterDescriptor of a table entry (type, description with unit, range, read-only)."""
    text = p.description if p.unit == '-' else f'{p.description} [{p.unit}]'
    if p.choices:
        text += f"; one of: {', '.join(p.choices)}"
    if not p.live:
        text += '; read-only (set at start-up)'
    d = ParameterDescriptor(type=ROS_TYPE[p.kind].value, description=text, read_only=not p.live)
    if p.low is None and p.high is None:
        return d
    if p.kind in ('double', 'double[]'):
        # ROS ranges include both ends: an open end is the next double inside it (x >= that
        # double is exactly x > the bound), and the rule is spelled out in the text
        lo = -math.inf if p.low is None else float(p.low)
        hi = math.inf if p.high is None else float(p.high)
        lo = math.nextafter(lo, math.inf) if p.low_open else lo
        hi = math.nextafter(hi, -math.inf) if p.high_open else hi
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        rule = p.bounds_text()
        d.additional_constraints = ('every element ' if p.kind == 'double[]' else '') + (
            rule if rule[0] in '<>' else f'in {rule}')
        if p.low_open or p.high_open:
            d.description += f'; {d.additional_constraints}'
    elif p.kind == 'int':
        lo = -_INT64 if p.low is None else int(p.low)
        hi = _INT64 if p.high is None else int(p.high)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _number_list(text: str):
    """A YAML list of numbers (not bools) as floats, else None ('[0.3, 1]' -> [0.3, 1.0])."""
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    if isinstance(v, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                   for x in v):
        return [float(x) for x in v]
    return None


def coerce(p: Param, param: Parameter):
    """The Python value of `param` in the kind of `p`, or ParameterError if it has another type."""
    t, v = param.type_, param.value
    kind = p.kind
    out = None
    if t == Type.NOT_SET and kind.endswith('[]'):
        return []  # `name: []` in a params file: rcl cannot type an empty YAML list
    if kind == 'double':
        if t in (Type.DOUBLE, Type.INTEGER):
            out = float(v)
    elif kind == 'double[]':
        if t in (Type.DOUBLE_ARRAY, Type.INTEGER_ARRAY):
            out = [float(x) for x in v]
        elif t in (Type.DOUBLE, Type.INTEGER):
            out = [float(v)]
        elif t in _ARRAYS and len(v) == 0:
            out = []
        elif t == Type.STRING:
            out = _number_list(v)
    elif kind == 'int':
        if t == Type.INTEGER:
            out = int(v)
        elif t == Type.DOUBLE and math.isfinite(v) and float(v).is_integer():
            out = int(v)
    elif kind == 'int[]':
        if t == Type.INTEGER_ARRAY:
            out = [int(x) for x in v]
        elif t == Type.INTEGER:
            out = [int(v)]
        elif t in _ARRAYS and len(v) == 0:
            out = []
    elif kind == 'string':
        if t == Type.STRING:
            out = str(v)
    elif kind == 'string[]':
        if t == Type.STRING_ARRAY:
            out = [str(x) for x in v]
        elif t in _ARRAYS and len(v) == 0:
            out = []
    elif kind == 'bool':
        if t == Type.BOOL:
            out = bool(v)
    if out is None and t == Type.NOT_SET and kind in ('double[]', 'string[]', 'int[]'):
        out = []  # `[]` in a params file or `-p name:=[]`: rcl gives it no type
    if out is None:
        shown = list(v) if isinstance(v, (list, tuple, array.array)) else v
        raise ParameterError(f'{p.name}: expected {kind}, got {t.name.lower()} {shown!r}')
    if kind in ('double', 'double[]'):
        vals = out if isinstance(out, list) else [out]
        if not all(math.isfinite(x) for x in vals):
            raise ParameterError(f'{p.name} = {out!r} must be finite')
    return out


def check_rules(p: Param, value) -> None:
    """The table's own rules: low / high (element-wise for arrays) and choices."""
    p.check(value)
    if p.choices and value not in p.choices:
        raise ParameterError(f"{p.name} = {value!r} must be one of: {', '.join(p.choices)}")


def unknown_message(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ''
    return f"unknown parameter '{name}'{hint}"


class NodeParameters:
    """The parameters of one node, declared from a core table.

    Parameters
    ----------
    node : rclpy.node.Node
    table : tuple of Param
        `PLANT_PARAMS` or `CONTROLLER_PARAMS`.
    validate : callable(values: dict, changed: tuple[str]) -> None
        Raises ValueError (ParameterError, DesignError, ...) if the merged `values` cannot run.
        Must not change the node (it runs in the on-set callback, which may still be refused).
    apply : callable(values: dict, changed: tuple[str]) -> None
        Takes an accepted change into use (post-set callback).
    """

    def __init__(self, node, table, *, validate=None, apply=None):
        self.node = node
        self.table = tuple(table)
        self.by_name = {p.name: p for p in self.table}
        self._validate = validate
        self._apply = apply
        self._values: dict = {}

    @property
    def values(self) -> dict:
        """The running values as a flat ``{name: value}`` dict (a copy)."""
        return dict(self._values)

    # ------------------------------------------------------------------ start-up
    def startup_values(self, overrides: dict, others=frozenset()) -> dict:
        """Table defaults merged with start-up overrides ``{name: Parameter}``; ParameterError.

        `others`: names that came only from a wildcard (``/**``) section of a params file --
        another node's parameters, not typos of ours (nodes/params_files.py): skipped.
        """
        for name in overrides:
            if name not in self.by_name and not is_foreign(name) and name not in others:
                raise ParameterError(unknown_message(name, self.by_name))
        values = {}
        for p in self.table:
            v = p.default
            if p.name in overrides:
                v = coerce(p, overrides[p.name])
                check_rules(p, v)
            values[p.name] = list(v) if isinstance(v, (list, tuple)) else v
        return values

    def declare(self) -> dict:
        """Declare everything with its start-up value and install the callbacks.

        Returns the flat values. Raises ParameterError for an unknown name, a value of a type
        that cannot be coerced, or one that breaks a table rule; the node's builders check the
        rest.
        """
        # rclpy keeps the --ros-args overrides for this node (params files, -p) here; it has no
        # public accessor in Jazzy.
        overrides = dict(getattr(self.node, '_parameter_overrides', {}) or {})
        for text in missing_section_warnings(self.node.get_fully_qualified_name()):
            self.node.get_logger().warn(text)  # a typo'd section: the defaults run
        values = self.startup_values(
            overrides, wildcard_only_names(self.node.get_fully_qualified_name()))
        node = self.node
        # Declared by type, then set with the (coerced) values before the callbacks exist: an
        # empty array cannot be declared as a typed default (rclpy infers BYTE_ARRAY from []).
        # Read-only parameters get their read-only descriptor after the value is in.
        final = {p.name: descriptor(p) for p in self.table}
        for p in self.table:
            writable = descriptor(p)
            writable.read_only = False
            node.declare_parameter(p.name, ROS_TYPE[p.kind], writable, ignore_override=True)
        results = node.set_parameters([Parameter(p.name, ROS_TYPE[p.kind], values[p.name])
                                       for p in self.table])
        for p, r in zip(self.table, results):
            if not r.successful:
                raise ParameterError(f'{p.name}: {r.reason}')
        for p in self.table:
            if final[p.name].read_only:
                node.set_descriptor(p.name, final[p.name])
        self._values = values
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        return dict(values)

    # ------------------------------------------------------------------ callbacks
    def _pre_set(self, params):
        out = []
        for prm in params:
            p = self.by_name.get(prm.name)
            if p is not None and prm.type_ != ROS_TYPE[p.kind]:
                try:
                    prm = Parameter(prm.name, ROS_TYPE[p.kind], coerce(p, prm))
                except ParameterError:
                    pass  # left as sent: rclpy refuses it as the wrong type
            out.append(prm)
        return out

    def _changes(self, params) -> dict:
        changed = {}
        for prm in params:
            p = self.by_name.get(prm.name)
            if p is None:
                continue
            v = coerce(p, prm)
            check_rules(p, v)
            changed[p.name] = v
        return changed

    def _on_set(self, params) -> SetParametersResult:
        try:
            changed = self._changes(params)
            if changed and self._validate is not None:
                self._validate({**self._values, **changed}, tuple(changed))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, params) -> None:
        try:
            changed = self._changes(params)
        except ValueError:  # cannot happen: on-set accepted the same list
            return
        if not changed:
            return
        self._values.update(changed)
        if self._apply is not None:
            try:
                self._apply(dict(self._values), tuple(changed))
            except Exception as exc:  # noqa: BLE001 -- a node must not die on a parameter set
                self.node.get_logger().error(
                    f'could not apply {", ".join(changed)}: {type(exc).__name__}: {exc}')


def startup_failure(logger, node_name: str, exc: BaseException) -> int:
    """Log a start-up error as one line and return exit code 2."""
    text = ' '.join(str(exc).split()) or type(exc).__name__
    if logger is not None:
        logger.fatal(f'parameter error: {text}')
    else:
        print(f'{node_name}: parameter error: {text}', file=sys.stderr, flush=True)
    return 2


# ---------------------------------------------------------------------- process plumbing
class ShutdownSignals:
    """SIGINT / SIGTERM set a flag the node's spin loop checks (a clean stop, not a traceback).

    The nodes initialise rclpy with ``SignalHandlerOptions.NO`` and install this instead, so the
    context is still valid while they log their summary and flush their last messages; the loop
    spins with a short timeout, so a signal is seen within that time.
    """

    def __init__(self):
        import signal
        self.received = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum, frame):  # noqa: ARG002
        self.received = signum

    def __bool__(self) -> bool:
        return self.received is not None


def _help(name: str, factory, args) -> None:
    from ..core.params.tables import CONTROLLER_PARAMS, PLANT_PARAMS
    from .usage import exit_on_help
    tables = {'arm_sim': PLANT_PARAMS, 'smc_controller': CONTROLLER_PARAMS}
    exit_on_help(name, tables.get(name, ()), sys.modules[factory.__module__].__doc__ or '',
                 sys.argv if args is None else args)


@contextlib.contextmanager
def teardown_deadline():
    """The DDS teardown of a process whose work is done (destroy_node, rclpy.shutdown) gets
    `TEARDOWN_TIMEOUT`; past it the process prints every thread's stack and exits 1.

    Seen once here: arm_sim's destroy_node blocked inside rmw_destroy_node (a new peer was
    matching as it left) holding the GIL, deaf to SIGINT, for good. faulthandler's watchdog is
    a C thread: it needs no GIL to print the stacks and leave."""
    import faulthandler
    try:
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT, exit=True)
    except (OSError, RuntimeError, ValueError, AttributeError):  # no usable stderr: no watchdog,
        pass                                                     # the teardown all the same
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def _scheduling(name: str, argv):
    """thread_priority, lock_memory, cpu_affinity applied (nodes/scheduling.py) for a node
    whose table has them; None for the others."""
    from ..core.params.tables import CONTROLLER_PARAMS, PLANT_PARAMS
    from . import scheduling
    table = {'arm_sim': PLANT_PARAMS, 'smc_controller': CONTROLLER_PARAMS}.get(name, ())
    names = {p.name for p in table}
    if 'thread_priority' not in names:
        return None
    return scheduling.apply(scheduling.request(name, argv, lockstep_rule='lockstep' in names))


def _check_declared(node, req) -> None:
    """Warn if the declared scheduling parameters differ from what was read before rclpy.init
    (a way of passing them that the early reader does not know)."""
    values = node.params.values
    asked = {'thread_priority': req.thread_priority, 'lock_memory': req.lock_memory,
             'cpu_affinity': list(req.cpu_affinity)}
    differ = {k: values[k] for k in asked if k in values and values[k] != asked[k]}
    if differ:
        node.get_logger().warn(f'scheduling parameters {differ} were not seen before rclpy.init '
                               f'(applied: {asked}); pass them with -p or --params-file')


def run_node(name: str, factory, args=None) -> int:
    """The main() of a node: ``--help`` (exit 0), the DDS profile TVSL_DDS_PROFILE chooses
    (nodes/dds.py), rclpy.init, the node (a bad start-up is
    one line and exit 2), spin until shutdown, SIGINT/SIGTERM or ``node.done``; the exit code is
    ``node.finish()``. The node provides ``begin()``, ``done`` and ``finish()``."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from .dds import load_profile
    from .executor import make_executor

    _help(name, factory, args)  # --help: before rclpy and DDS, exit 0
    try:  # before rclpy.init: the DDS threads inherit the policy (nodes/scheduling.py)
        sched = _scheduling(name, sys.argv if args is None else args)
    except ValueError as exc:
        return startup_failure(None, name, exc)
    dds_line = load_profile(name)  # TVSL_DDS_PROFILE (nodes/dds.py)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 -- e.g. an unreadable --params-file
        return startup_failure(None, name, exc)
    stop = ShutdownSignals()
    node = None
    try:
        try:
            node = factory()
        except ValueError as exc:  # ParameterError, DesignError, ModelError, ...
            return startup_failure(rclpy.logging.get_logger(name), name, exc)
        node.get_logger().info(dds_line)
        if sched is not None:
            sched.log(node.get_logger())
            _check_declared(node, sched.request)
        executor = make_executor(node)  # TVSL_EXECUTOR=default: rclpy's own
        try:
            node.begin()
            while rclpy.ok() and not node.done and not stop:
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return node.finish()
    finally:
        with teardown_deadline():
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
