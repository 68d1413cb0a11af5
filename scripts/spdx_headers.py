#!/usr/bin/env python3
# SPDX-License-Identifier: Apache-2.0
"""Give every Python source of the repository an SPDX license line.

    python scripts/spdx_headers.py            # insert the line where it is missing
    python scripts/spdx_headers.py --check    # only list the files without it (exit 1)
    python scripts/spdx_headers.py PATH ...   # only these files or folders

The line is ``# SPDX-License-Identifier: Apache-2.0``, the license of package.xml and
LICENSE. It goes on the first line, or after the shebang and the PEP 263 encoding
line where a file has them (both must stay on the first two lines to work). A comment
line before the module docstring leaves the docstring the module's ``__doc__``.

Files: those git tracks (``git ls-files '*.py'``) under each PATH (default: the
repository root); outside a git checkout, every ``.py`` file under it except hidden
folders, byte-code caches and build output. A file whose header names another license
is reported and left alone. Line endings are kept.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
import io
from pathlib import Path
import re
import subprocess
import sys
import tokenize

LICENSE_ID = 'Apache-2.0'
HEADER = f'# SPDX-License-Identifier: {LICENSE_ID}'
REPO = Path(__file__).resolve().parents[1]

#: How far down an existing SPDX line is looked for (shebang, encoding, a copyright line).
_HEAD_LINES = 5
_SPDX_RE = re.compile(r'^#\s*SPDX-License-Identifier:\s*(?P<id>\S.*?)\s*$')
# PEP 263: the encoding declaration, valid on line 1 or 2 only.
_CODING_RE = re.compile(r'^[ \t\f]*#.*?coding[:=][ \t]*[-\w.]+')
_SKIP_DIRS = {'__pycache__', 'build', 'install', 'log', 'out'}


def python_files(paths: Sequence[Path]) -> list[Path]:
    """Return the ``.py`` files under ``paths``, sorted: git's tracked ones if possible."""
    found: set[Path] = set()
    for path in paths:
        path = path.resolve()
        if path.is_file():
            found.add(path)
            continue
        tracked = _git_tracked(path)
        if tracked is not None:
            found.update(tracked)
            continue
        for file in path.rglob('*.py'):
            rel = file.relative_to(path).parts[:-1]
            if not any(p.startswith('.') or p in _SKIP_DIRS for p in rel):
                found.add(file)
    return sorted(found)


def _git_tracked(folder: Path) -> list[Path] | None:
    """Tracked ``.py`` files under ``folder``, or None outside a git work tree."""
    try:
        proc = subprocess.run(
            ['git', '-C', str(folder), 'ls-files', '-z', '--full-name', '--', '*.py'],
            capture_output=True, text=True, check=False)
        top = subprocess.run(['git', '-C', str(folder), 'rev-parse', '--show-toplevel'],
                             capture_output=True, text=True, check=False)
    except OSError:  # no git on PATH
        return None
    if proc.returncode != 0 or top.returncode != 0:
        return None
    root = Path(top.stdout.strip())
    files = (root / name for name in proc.stdout.split('\0') if name)
    # A tracked file deleted in the work tree has nothing to check.
    return [f for f in files if f.is_file()]


def license_of(text: str) -> str | None:
    """Return the SPDX identifier in the first lines of ``text``, or None."""
    for line in text.splitlines()[:_HEAD_LINES]:
        match = _SPDX_RE.match(line)
        if match:
            return match.group('id')
    return None


def with_header(text: str) -> str:
    """Return ``text`` with :data:`HEADER` inserted after any shebang and encoding line."""
    bom = '\ufeff' if text.startswith('\ufeff') else ''
    lines = text[len(bom):].splitlines(keepends=True)
    newline = '\r\n' if lines and lines[0].endswith('\r\n') else '\n'
    if lines and _CODING_RE.match(lines[0]):
        at = 1
    elif len(lines) > 1 and lines[0].lstrip().startswith('#') and _CODING_RE.match(lines[1]):
        at = 2  # a shebang (or other comment), then the encoding line
    elif lines and lines[0].startswith('#!'):
        at = 1
    else:
        at = 0
    if at and not lines[at - 1].endswith(('\n', '\r')):
        lines[at - 1] += newline  # the file ends on that line
    lines.insert(at, HEADER + newline)
    return bom + ''.join(lines)


def run(files: Iterable[Path], check: bool, out=sys.stdout) -> int:
    """Check (``check``) or fix every file; return the exit code (0: all have the line)."""
    missing, other, fixed = [], [], []
    for file in files:
        raw = file.read_bytes()
        # The file's own encoding (PEP 263 line or BOM; UTF-8 by default), written back.
        encoding, _ = tokenize.detect_encoding(io.BytesIO(raw).readline)
        text = raw.decode(encoding)
        found = license_of(text)
        if found == LICENSE_ID:
            continue
        if found is not None:
            other.append(f'{file}: SPDX-License-Identifier {found}, not {LICENSE_ID}')
            continue
        if check:
            missing.append(str(file))
            continue
        # Bytes in, bytes out: the text's own line endings are kept.
        file.write_bytes(with_header(text).encode(encoding))
        fixed.append(str(file))
    for line in fixed:
        print(f'added: {line}', file=out)
    for line in missing:
        print(f'missing: {line}', file=out)
    for line in other:
        print(f'other license: {line}', file=out)
    if missing:
        print(f'{len(missing)} file(s) without "{HEADER}": run python scripts/spdx_headers.py',
              file=out)
    return 1 if missing or other else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('paths', nargs='*', type=Path, default=[REPO],
                        help='files or folders (default: the repository root)')
    parser.add_argument('--check', action='store_true',
                        help='change nothing; exit 1 if a file lacks the line')
    args = parser.parse_args(argv)
    return run(python_files(args.paths), args.check)


if __name__ == '__main__':
    sys.exit(main())
