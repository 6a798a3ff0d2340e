"""The docs' promises: the README's two commands first and its length, the parameter reference
equal to the tables, and every generated numeric section (python -m tools.readme_tables)
equal to what the code gives now, wherever in README.md and docs/*.md it stands."""
import re
from pathlib import Path

import pytest

from tools import readme_tables
from tvsl_control.cli.param_reference import reference

README = Path(__file__).resolve().parents[1] / 'README.md'
DOCS = readme_tables.docs_text  # README.md and docs/*.md, one text


def test_readme_starts_with_the_two_commands():
    text = README.read_text()
    first_block = text.split('```')[1]
    assert 'make demo' in first_block and 'make test' in first_block


def test_readme_is_a_page_a_newcomer_reads_and_links_the_docs():
    """README.md at most ~150 lines, every docs page it links exists (issue 26: the user guide and
    the results moved to docs/)."""
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    links = re.findall(r'\]\(([^)#]+\.(?:md|png))\)', text)
    assert {'docs/user-guide.md', 'docs/results.md', 'docs/reliability.md'} <= set(links), links
    for link in links:
        assert (README.parent / link).is_file(), link
    for page in readme_tables.doc_files()[1:]:
        for link in re.findall(r'\]\(([^)#:]+\.(?:md|png))\)', page.read_text()):
            assert (page.parent / link).is_file(), (page.name, link)


def test_parameter_reference_is_generated_from_the_descriptors():
    text = DOCS()
    m = re.search(r'<!-- param-reference:begin -->\n(.*)\n<!-- param-reference:end -->', text, re.S)
    assert m, 'README lacks the parameter reference markers'
    assert m.group(1) == reference(), 'regenerate: python -m tvsl_control.cli.param_reference'


# The numeric sections (reproduction tables, findings): each equal to what the code prints now,
# to the last printed digit. One run of each scenario serves every section (cached).
@pytest.mark.parametrize('name', [n for n in readme_tables.SECTIONS if n != 'param-reference'
                                  and n not in readme_tables.HELD_ELSEWHERE])
def test_numeric_sections_are_what_the_code_gives(name):
    body = readme_tables.section(DOCS(), name)
    assert body is not None, f'no doc holds the markers of section {name}'
    computed = readme_tables.SECTIONS[name]()
    if name in readme_tables.HOST_SENSITIVE:  # (its margin and why: readme_tables)
        assert readme_tables.same_section(name, body, computed), \
            f'{body}\n!=\n{computed}\nregenerate: python -m tools.readme_tables --write'
    else:
        assert body == computed, 'regenerate: python -m tools.readme_tables --write'


def test_a_host_sensitive_section_is_held_to_its_margin_and_its_words():
    """delay-findings' numbers may differ by their stated margin, nothing else may; the margin
    is the one the docs state ('test_readme holds this table within 10 %')."""
    name = 'delay-findings'
    margin = readme_tables.HOST_SENSITIVE[name]
    m = re.search(r'test_readme holds this table within ([0-9.]+) % '
                  r'\(`readme_tables.HOST_SENSITIVE`\)', ' '.join(DOCS().split()))
    assert m and float(m.group(1)) / 100 == margin
    body = '| dtsmc | [8.9e-05, 6.0e-05] | diverged |'
    assert readme_tables.same_section(name, body, body.replace('8.9e-05', '8.7e-05'))
    inside = f'{8.9e-05 * (1 - 0.9 * margin):.3e}'
    outside = f'{8.9e-05 * (1 - 1.2 * margin):.3e}'
    assert readme_tables.same_section(name, body, body.replace('8.9e-05', inside))
    assert not readme_tables.same_section(name, body, body.replace('8.9e-05', outside))
    assert not readme_tables.same_section(name, body, body.replace('diverged', '[1.0e-05]'))
    assert not readme_tables.same_section(name, body, body.replace('dtsmc', 'dlsmc'))
    assert not readme_tables.same_section(name, None, body)
    # every other section: to the last digit
    assert not readme_tables.same_section('paper001-findings', body,
                                          body.replace('8.9e-05', '8.8e-05'))


def test_the_section5_table_carries_its_margin_on_dtsmcs_rows_only():
    """reproduce-paper001: a DTSMC row's numbers may move by the README's stated 15 %, a
    DLSMC row's not by one digit, and the words of both rows not at all."""
    name = 'reproduce-paper001'
    printed = readme_tables.section(DOCS(), name)
    words = ' '.join(DOCS().split())
    pct = float(re.search(r"DTSMC's rows carry the host's rounding .*?: `test_readme` holds them "
                          r"within (\d+) %, the DLSMC rows to the last digit", words)[1])
    assert readme_tables.HOST_SENSITIVE[name] == pct / 100
    lines = printed.split('\n')
    (i,) = [k for k, ln in enumerate(lines) if ln.startswith('dtsmc   0.004')]
    (j,) = [k for k, ln in enumerate(lines) if ln.startswith('dlsmc   0.004')]

    def changed(k, old, new):
        assert old in lines[k]
        return '\n'.join(lines[:k] + [lines[k].replace(old, new, 1)] + lines[k + 1:])
    assert readme_tables.same_section(name, printed, changed(i, '7.26e-05', '6.64e-05'))
    assert not readme_tables.same_section(name, printed, changed(i, '7.26e-05', '5.90e-05'))
    assert not readme_tables.same_section(name, printed, changed(i, 'dtsmc', 'dlsmc'))
    assert not readme_tables.same_section(name, printed, changed(j, '1.29e-03', '1.30e-03'))


def test_the_section5_findings_carry_the_margin_on_dtsmcs_figures_only():
    """paper001-findings: a figure from DTSMC's runs may move by the docs' stated 15 %, a DLSMC
    figure not by one digit, and the words not at all."""
    name = 'paper001-findings'
    printed = readme_tables.section(DOCS(), name)
    words = ' '.join(DOCS().split())
    pct = float(re.search(r"The findings below quote these runs and are held alike: their figures "
                          r"from DTSMC's runs \(.*?\) within (\d+) %, DLSMC's to the last digit",
                          words)[1])
    assert readme_tables.HOST_SENSITIVE[name] == pct / 100
    fields = readme_tables.template_fields(name, printed)
    assert fields is not None and fields['T_ms'] == '2'

    def moved(field, factor):
        value = fields[field]
        new = re.sub(r'\d+(?:\.\d+)?(?:e[-+]?\d+)?', lambda m: f'{float(m[0]) * factor:.3g}',
                     value)
        return printed.replace(value, new, 1)
    for field in ('dtsmc_rms', 'dtsmc_torque_kNm', 'better', 'band', 'dtsmc_growth'):
        assert readme_tables.same_section(name, printed, moved(field, 1 + 0.8 * pct / 100)), field
        assert not readme_tables.same_section(name, printed, moved(field, 1 + 1.3 * pct / 100)), \
            field
    for field in ('dlsmc_rms', 'dlsmc_torque_Nm', 'dlsmc_growth'):
        assert not readme_tables.same_section(name, printed, moved(field, 1.02)), field
    assert not readme_tables.same_section(name, printed, printed.replace('the paper says',
                                                                         'the paper said'))


def test_readme_tables_check_names_a_drifted_section(tmp_path):
    """--check exits 1 naming the section whose text differs (here a table digit changed)."""
    (page,) = [p for p in readme_tables.doc_files()
               if readme_tables.section(p.read_text(), 'param-reference') is not None]
    text = page.read_text()
    body = readme_tables.section(text, 'param-reference')
    broken = tmp_path / page.name
    broken.write_text(readme_tables.splice(text, 'param-reference', body.replace('0.002', '0.003', 1)))
    assert readme_tables.section(broken.read_text(), 'param-reference') != body
    saved = dict(readme_tables.SECTIONS)
    try:   # only the cheap section: the check itself is what is tested
        readme_tables.SECTIONS.clear()
        readme_tables.SECTIONS['param-reference'] = reference
        assert readme_tables.main(['--check', '--docs', str(broken)]) == 1
        assert readme_tables.main(['--check']) == 0
        # a section no doc holds is drift too
        assert readme_tables.main(['--check', '--docs', str(README)]) == 1
    finally:
        readme_tables.SECTIONS.clear()
        readme_tables.SECTIONS.update(saved)


def _bench_row(measured: str) -> list[str]:
    """The cells of BENCHMARKS.md's figure row whose 'measured' column is `measured`."""
    rows = [[c.strip() for c in line.strip().strip('|').split('|')]
            for line in (README.parent / 'BENCHMARKS.md').read_text().splitlines()
            if line.startswith('| ')]
    found = [r for r in rows if len(r) > 1 and r[1] == measured]
    assert len(found) == 1, f'BENCHMARKS.md has {len(found)} rows "{measured}"'
    return found[0]


def test_the_user_guides_loaded_host_costs_are_benchmarks_md():
    """docs/user-guide.md quotes what a loaded host costs from `make bench`: each figure is the
    BENCHMARKS.md cell it names, as printed there (a rerun of make bench that moves them fails
    here until the guide says the new ones)."""
    words = ' '.join(DOCS().split())
    num = r'([0-9.]+)'
    m = re.search(re.escape(
        'at the ordinary scheduler NUM % of the steps without a fresh command in two processes, '
        'NUM % with the two nodes in one process (`tvsl_demo --compose`); with '
        '`thread_priority: 50` + `lock_memory: true` on both nodes NUM % and NUM %, p99 '
        'state-to-command latency NUM us and NUM us.').replace('NUM', num), words)
    assert m, 'the user guide no longer quotes the loaded-host costs'
    ordinary2, ordinary1, fifo2, fifo1, p99_2, p99_1 = m.groups()
    prefix = '1 kHz, {}, thread_priority 50 + lock_memory, two busy loops beside: {}'
    late2 = _bench_row(prefix.format('2 processes', 'late commands [%]'))
    late1 = _bench_row(prefix.format('composed', 'late commands [%]'))
    lat2 = _bench_row(prefix.format('2 processes', 'state-to-command latency'))
    lat1 = _bench_row(prefix.format('composed', 'state-to-command latency'))
    # columns: figure, measured, median, p99, baseline, baseline median, baseline p99, ...
    assert (late2[2], late2[5]) == (f'{fifo2} %', f'{ordinary2} %'), late2
    assert (late1[2], late1[5]) == (f'{fifo1} %', f'{ordinary1} %'), late1
    assert (lat2[3], lat1[3]) == (f'{p99_2} us', f'{p99_1} us'), (lat2, lat1)


def test_the_user_guides_idle_cpu_costs_are_benchmarks_md():
    """The user guide's cpu_dma_latency figures are BENCHMARKS.md's cells (alone, FIFO 50:
    without the request, the baseline; with it, the median)."""
    words = ' '.join(DOCS().split())
    num = r'([0-9.]+)'
    m = re.search(re.escape(
        'alone at `thread_priority: 50` + `lock_memory: true`, NUM % -> NUM % of the steps '
        'without a fresh command in two processes and NUM % -> NUM % composed').replace(
        'NUM', num), words)
    assert m, 'the user guide no longer quotes what cpu_dma_latency buys'
    two_before, two_after, one_before, one_after = m.groups()
    what = '1 kHz, {}, thread_priority 50 + lock_memory + cpu_dma_latency 0, alone: late ' \
        'commands [%]'
    two, one = _bench_row(what.format('2 processes')), _bench_row(what.format('composed'))
    assert (two[5], two[2]) == (f'{two_before} %', f'{two_after} %'), two
    assert (one[5], one[2]) == (f'{one_before} %', f'{one_after} %'), one


def test_architecture_quotes_benchmarks_md():
    """docs/architecture.md's figures from make bench are BENCHMARKS.md's cells: the batch
    against Plant run by run, and the lean spin loop against rclpy's executors."""
    words = ' '.join((README.parent / 'docs' / 'architecture.md').read_text().split())
    m = re.search(r'1000 paper 001 runs of 10 s take ([0-9.]+) s \(DLSMC\) and ([0-9.]+) s '
                  r'\(DTSMC\), against ([0-9.]+) s and ([0-9.]+) s for `Plant`', words)
    assert m, 'architecture.md no longer quotes the batch'
    dl = _bench_row('dlsmc: 1000 runs x 10 s, substeps = 1')
    dt = _bench_row('dtsmc: 1000 runs x 10 s, substeps = 1')
    assert m.groups() == tuple(c.split()[0] for c in (dl[2], dt[2], dl[5], dt[5]))
    m = re.search(r"lockstep figure, 3 processes: ([0-9.]+)x real time, against ([0-9.]+)x with "
                  r"rclpy's SingleThreadedExecutor and ([0-9.]+)x with its EventsExecutor", words)
    assert m, 'architecture.md no longer quotes the executors'
    lean = _bench_row('3 processes with recorder, T = 2 ms, 30 s wall clock incl. start-up, '
                      'sim time / wall time')
    single = _bench_row("3 processes spun by rclpy's SingleThreadedExecutor, everything else "
                        'lean')
    events = [r for r in (README.parent / 'BENCHMARKS.md').read_text().splitlines()
              if r.startswith("| DDS lockstep | 3 processes spun by rclpy's EventsExecutor")]
    assert len(events) == 1
    events = [c.strip() for c in events[0].strip().strip('|').split('|')]
    assert m.groups() == tuple(c.rstrip('x') for c in (lean[2], single[2], events[2]))
