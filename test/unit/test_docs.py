# SPDX-License-Identifier: Apache-2.0
"""The README and docs/ point at what the repository has, and state the present.

Every relative Markdown link resolves (the file exists; a ``#anchor`` names a heading of
that file, by GitHub's slug rule), every repository path and Python file a page names
exists, every ``exca_funnel_control.*`` / ``exca_plant_sim.*`` module it names is one, and
no page outside CHANGELOG.md tells history ("session").
"""

from __future__ import annotations

import functools
from pathlib import Path
import re

import pytest

REPO = Path(__file__).resolve().parents[2]
PAGES = [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]
SOURCE_DIRS = ('exca_funnel_control', 'exca_plant_sim', 'scripts', 'launch', 'test')
LINK = re.compile(r'(?<!!)\[[^\]]*\]\(([^)\s]+)\)')
#: a path from the repository's root, ending in a file suffix or a folder's slash
REPO_PATH = re.compile(r'(?<![\w/.$<-])((?:exca_funnel_control|exca_plant_sim|config|scripts|'
                       r'launch|test|docs|shared)/[\w./-]*(?:\.\w+|/))')
PY_FILE = re.compile(r'`([\w/]+\.py)(?:::\w+)?`')
#: "run G", "runs C and D", "commit 9d11f66", "b401149-dirty"
HISTORY = re.compile(r'(?i:\bruns?) [A-Z]\b|\bcommit [0-9a-f]{7,40}\b|\b[0-9a-f]{7}-dirty\b')
MODULE = re.compile(r'(?<![\w/.])((?:exca_funnel_control|exca_plant_sim)(?:\.\w+)+)')


@functools.cache
def python_files() -> tuple[str, ...]:
    """Every Python file of the repository, as a path from its root."""
    return tuple(p.relative_to(REPO).as_posix() for top in SOURCE_DIRS
                 for p in (REPO / top).rglob('*.py'))


def prose(path: Path) -> str:
    """Return the page without its fenced code blocks (commands, not links)."""
    return re.sub(r'^```.*?^```', '', path.read_text(encoding='utf-8'), flags=re.M | re.S)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r'[^\w\- ]', '', heading.strip().lower()).replace(' ', '-')


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in prose(path).splitlines():
        m = re.match(r'#{1,6}\s+(.*)', line)
        if not m:
            continue
        s = slug(m.group(1))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f'{s}-{n}')
    return out


def test_slug_follows_githubs_rule() -> None:
    assert slug('Before C1 runs a machine: commission it') == \
        'before-c1-runs-a-machine-commission-it'
    assert slug('`funnel_controller`') == 'funnel_controller'
    assert slug('Cylinder areas: the reading, and its plausibility') == \
        'cylinder-areas-the-reading-and-its-plausibility'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_relative_link_resolves(page: Path) -> None:
    broken = []
    for target in LINK.findall(prose(page)):
        if re.match(r'[a-z]+:', target):            # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition('#')
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            broken.append(f'{target}: no file {dest.relative_to(REPO)}')
        elif anchor and dest.suffix == '.md' and anchor not in anchors(dest):
            broken.append(f'{target}: no heading #{anchor} in {dest.name}')
    assert not broken, f'{page.name}: ' + '; '.join(broken)


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_every_repository_path_and_module_named_exists(page: Path) -> None:
    text = page.read_text(encoding='utf-8')
    files = python_files()
    missing = [p for p in REPO_PATH.findall(text) if not (REPO / p).exists()]
    missing += [f for f in PY_FILE.findall(text)
                if not any(x == f or x.endswith('/' + f) for x in files)]
    for name in MODULE.findall(text):
        parts = name.split('.')
        # the longest prefix that is a package or module; the rest are attributes
        if not any((REPO.joinpath(*parts[:k]).with_suffix('.py')).exists()
                   or (REPO.joinpath(*parts[:k]) / '__init__.py').exists()
                   for k in range(len(parts), 1, -1)):
            missing.append(name)
    assert not missing, f'{page.name} names what the repository does not have: {missing}'


@pytest.mark.parametrize('page', PAGES, ids=lambda p: p.name)
def test_no_page_tells_history(page: Path) -> None:
    """History lives in CHANGELOG.md and git; the pages state the present."""
    hits = [line.strip() for line in page.read_text(encoding='utf-8').splitlines()
            if HISTORY.search(line) or re.search(r'\bsessions?\b', line, re.IGNORECASE)]
    assert not hits, f'{page.name}: {hits}'


def test_the_check_finds_a_broken_link_and_history(tmp_path: Path) -> None:
    page = tmp_path / 'page.md'
    page.write_text('# Title\n\n[ok](#title) [gone](nothere.md) [bad](#nope)\n'
                    '```\n[in code](ignored.md)\n```\n', encoding='utf-8')
    found = list(LINK.findall(prose(page)))
    assert found == ['#title', 'nothere.md', '#nope']
    assert anchors(page) == {'title'}
    assert HISTORY.search('at commit 9d11f66') and HISTORY.search('Run G, the same')
    assert not HISTORY.search('run C1 on the plant') and not HISTORY.search('runs 20 s')
    assert REPO_PATH.findall('see `exca_funnel_control/control/gone.py` and docs/x.md') == \
        ['exca_funnel_control/control/gone.py', 'docs/x.md']
