"""mcap_recorder's parameters come from RECORDER_PARAMS like the other nodes' (real processes)."""
from __future__ import annotations

from test_lifecycle import probe  # noqa: F401 -- the fixture
from test_nodes import Params, finish

REC = 'tvsl_control.nodes.mcap_recorder'


def test_integer_flush_period_is_accepted_and_read_back_as_seconds(ros, probe, tmp_path):
    params = Params(probe, 'mcap_recorder')
    probe.start()
    rec = ros.start(REC, '--ros-args', '-p', f'output:={tmp_path / "bag"}',
                    '-p', 'flush_period:=1')  # what `-p` and `ros2 param` send: an INTEGER
    assert params.client.wait_for_services(timeout_sec=20.0)
    assert params.value('flush_period') == 1.0
    flush, output = params.describe(['flush_period', 'output'])
    assert flush.read_only and 's]' in flush.description and output.read_only
    out = ros.stop(rec)
    assert rec.returncode == 0 and 'Traceback' not in out, out


def test_typos_and_wrong_types_exit_2_in_one_line(ros, tmp_path):
    for arg, why in (('flush_perod:=1', "unknown parameter 'flush_perod' (did you mean "
                                        "'flush_period'?)"),
                     ('flush_period:=soon', 'flush_period: expected double, got string'),
                     ('flush_period:=-1.0', 'flush_period = -1.0 must be >= 0')):
        rec = ros.start(REC, '--ros-args', '-p', f'output:={tmp_path / "bag"}', '-p', arg)
        rc, out = finish(ros, rec, timeout=60.0)
        assert rc == 2 and why in out, (arg, out)
        assert 'Traceback' not in out and len(out.strip().splitlines()) == 1, (arg, out)
        assert not (tmp_path / 'bag').exists()
