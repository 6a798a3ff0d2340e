"""Studies a control engineer asks for, on the in-process simulator (no ROS needed).

=============  ===========================================================================
study          question
=============  ===========================================================================
sampling       paper 001, T = 2 ms ... 160 ms: error and band vs T, eqs. (17), (34); QSM loss
fixed_line     paper 000: the TVSL vs a fixed line of the same final slope and limits
landscape      paper 000: J(A) of eq. (12), the limits, A_opt and closed-loop points on it
robustness     Monte Carlo over D^, C^, G^, F^, disturbance amplitude and friction, per law
chattering     paper 001 eq. (47): sign vs boundary-layer width, chattering vs error
delay          every law: command delay x inertia estimate, where each keeps its promises
=============  ===========================================================================

Each module has ``run(samples=None, workers=None, scheduler=None) -> dict`` and
``plot(result, out_dir)``; `runner.run_many` spreads the runs over local processes or a Dask
cluster; `common.write_outputs` writes NAME.json, NAME.csv and the PNGs. Command line:
``tvsl_study {sampling,fixed-line,landscape,robustness,chattering,delay,all}``.
"""
from importlib import import_module

#: CLI name -> module name, in the order `tvsl_study all` runs them.
STUDIES = {
    'sampling': 'sampling',
    'fixed-line': 'fixed_line',
    'landscape': 'landscape',
    'robustness': 'robustness',
    'chattering': 'chattering',
    'delay': 'delay',
}


def study_module(name: str):
    """The module of a study by CLI name ('fixed-line') or module name ('fixed_line')."""
    mod = STUDIES.get(name, name)
    if mod not in STUDIES.values():
        raise KeyError(f'unknown study {name!r}; one of {", ".join(STUDIES)}')
    return import_module(f'{__name__}.{mod}')
