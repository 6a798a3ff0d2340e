"""README.md's and docs/architecture.md's prose figures, read from the pages and held against
what they describe (issue 27: a printed number is generated, asserted, or removed)."""
from __future__ import annotations

import re
from pathlib import Path

import yaml

from tvsl_control.core.dynamics.load import load_model

ROOT = Path(__file__).resolve().parents[1]


def _words(page: str) -> str:
    return ' '.join((ROOT / page).read_text().split())


def _find(page: str, pattern: str) -> tuple:
    m = re.search(pattern, _words(page))
    assert m, (page, pattern)
    return m.groups()


def test_readme_names_the_demos_sample_time_and_the_soaks_length():
    (ms,) = _find('README.md', r'law \(5\) as printed, sampled at (\d+) ms, chatters')
    config = yaml.safe_load((ROOT / 'config' / 'paper000_tvsl.yaml').read_text())
    assert {c['ros__parameters']['sample_time'] for c in config.values()} == {int(ms) * 1e-3}
    (minutes,) = _find('README.md', r'`make soak` runs the pipeline for (\d+) simulated minutes')
    soak = re.search(r'^soak:.*?\n\t(.*?)\n\n', (ROOT / 'Makefile').read_text(), re.S | re.M)[1]
    assert f'--duration {int(minutes) * 60} ' in soak


def test_readme_names_the_benchmarks_report_bag():
    """'the report on a 1-hour bag': the bag `make bench` writes for its itae_report rows."""
    import inspect

    from benchmarks import bag_figures, bagfile
    (hours,) = _find('README.md', r'the report on a (\d+)-hour bag')
    full = int(hours) * 3600.0
    assert inspect.signature(bagfile.write_pipeline_bag).parameters['duration'].default == full
    assert f'duration = 360.0 if ctx.quick else {full}' in \
        inspect.getsource(bag_figures.itae_report_figure)


def test_architecture_model_scale_of_an_arm_model():
    (one,) = _find('docs/architecture.md', r'the ModelScale of the estimate; all (\d+) for an '
                                           r'ArmModel')
    scale = load_model('planar_2dof').scale
    values = [getattr(scale, f) for f in scale.__dataclass_fields__]
    assert values and all(v == float(one) for v in values), scale


def test_architecture_module_length_rule_holds():
    """'A module past ~600 lines holds two concepts: split it along them.': no module of the
    package is past it."""
    (limit,) = _find('docs/architecture.md', r'A module past ~(\d+) lines holds two concepts')
    long = {str(p.relative_to(ROOT)): n for p in (ROOT / 'tvsl_control').rglob('*.py')
            if (n := len(p.read_text().splitlines())) > int(limit)}
    assert not long, long


def test_the_speed_rule_is_stated_alike():
    """The speed mechanisms' rule ('kept only where they buy 30 % or more') in architecture.md
    and docs/speed_mechanisms.md (which BENCHMARKS.md includes) is one threshold."""
    (a,) = _find('docs/architecture.md', r'kept only where they buy (\d+) % or more')
    (b,) = _find('docs/speed_mechanisms.md', r'kept only where it bought about (\d+) % or more')
    assert a == b
