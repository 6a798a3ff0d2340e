"""What the studies share: scenario runs as picklable tasks, steady-state figures, output files.

Every study module has ``NAME``, ``DEFAULT_SAMPLES``, ``FIGURES`` (the PNG names it writes),
``run(samples=None, workers=None, scheduler=None, **options) -> dict`` and
``plot(result, out_dir) -> list[Path]``. The result dict holds ``study``, ``settings``,
``findings`` (the numbers the README and the tests quote), ``rows`` (one flat dict per run and
joint: the CSV) and optionally ``series`` (time series for the figures; not in the JSON).
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..core.sim.scenario import load_scenario

#: Steady state of paper 001's runs: after the transient, as in `reproduce paper001` [s].
STEADY_STATE_FROM = 3.0


class StudyError(RuntimeError):
    """A study cannot run or cannot write its outputs (the message says why)."""


def scenario(name: str, plant: dict | None = None, controller: dict | None = None):
    """A scenario with overrides; T given once (``plant['sample_time']``) is set on both nodes."""
    plant = dict(plant or {})
    controller = dict(controller or {})
    if 'sample_time' in plant and 'sample_time' not in controller:
        controller['sample_time'] = plant['sample_time']
    return load_scenario(name).with_overrides(plant=plant, controller=controller)


def steady(r, t_from: float = STEADY_STATE_FROM):
    """Boolean mask of the samples at t >= t_from (all of them if the run is shorter)."""
    late = r.t >= t_from - 1e-12
    return late if np.any(late) else np.ones(r.t.size, dtype=bool)


def rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def finite_or_none(x):
    """JSON-safe number: NaN and +-inf become None (JSON has neither)."""
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def jsonable(obj):
    """Nested dicts/lists/arrays of numpy values -> plain JSON values (non-finite -> None)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    return finite_or_none(obj)


def output_paths(module, out_dir) -> list[Path]:
    """Every file a study writes into out_dir: NAME.json, NAME.csv and its FIGURES."""
    out = Path(out_dir)
    return [out / f'{module.NAME}.json', out / f'{module.NAME}.csv'] + \
        [out / f for f in module.FIGURES]


def check_writable(modules, out_dir, overwrite: bool) -> None:
    """Refuse (StudyError) if any output of `modules` exists in out_dir and not `overwrite`."""
    if overwrite:
        return
    existing = [p for m in modules for p in output_paths(m, out_dir) if p.exists()]
    if existing:
        names = ', '.join(str(p) for p in existing[:4]) + (' ...' if len(existing) > 4 else '')
        raise StudyError(f'{len(existing)} output file(s) exist ({names}); '
                         'pass --overwrite to replace them')


def write_csv(rows: list[dict], path: Path) -> Path:
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=keys, restval='')
        w.writeheader()
        for r in rows:
            w.writerow({k: ('' if v is None else v) for k, v in jsonable(r).items()})
    return path


def write_outputs(module, result: dict, out_dir, overwrite: bool = False) -> list[Path]:
    """NAME.json (result without its series), NAME.csv (rows) and the figures, in out_dir."""
    out = Path(out_dir)
    check_writable([module], out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    doc = {k: v for k, v in result.items() if k != 'series'}
    p_json = out / f'{module.NAME}.json'
    p_json.write_text(json.dumps(jsonable(doc), indent=2) + '\n')
    paths = [p_json, write_csv(result['rows'], out / f'{module.NAME}.csv')]
    paths += module.plot(result, out)
    return paths
