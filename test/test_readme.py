"""The README's promises: the two commands first, the parameter reference equal to the tables."""
import re
from pathlib import Path

from tvsl_control.cli.param_reference import reference

README = Path(__file__).resolve().parents[1] / 'README.md'


def test_readme_starts_with_the_two_commands():
    text = README.read_text()
    first_block = text.split('```')[1]
    assert 'make demo' in first_block and 'make test' in first_block


def test_parameter_reference_is_generated_from_the_descriptors():
    text = README.read_text()
    m = re.search(r'<!-- param-reference:begin -->\n(.*)\n<!-- param-reference:end -->', text, re.S)
    assert m, 'README lacks the parameter reference markers'
    assert m.group(1) == reference(), 'regenerate: python -m tvsl_control.cli.param_reference'
