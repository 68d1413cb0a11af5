# SPDX-License-Identifier: Apache-2.0
"""Find the package's shared files: ``share/exca_funnel_control/{package.xml, config/}``.

The same code runs from a colcon install, a pip install and a source
checkout, so the share directory is looked up, never assumed. The first of
these that exists wins:

1. ``$EXCA_FUNNEL_CONTROL_SHARE``, if set and not empty (an explicit choice:
   if it names no directory, that is an error, not a reason to look further);
2. the ament index (``ament_index_python.get_package_share_directory``), when
   importable and ``AMENT_PREFIX_PATH`` lists a prefix holding the package:
   the colcon / ``ros2 run`` case;
3. the install prefix this module was imported from, derived from its own
   path: ``<prefix>/lib/pythonX.Y/site-packages/exca_funnel_control`` gives
   ``<prefix>/share/exca_funnel_control`` and ``pip install --target T`` gives
   ``T/share/exca_funnel_control``. This covers ``pip install --prefix`` /
   ``--user`` and a colcon install used through PYTHONPATH alone;
4. ``sys.prefix/share/exca_funnel_control``: a non-editable ``pip install``
   into the running environment;
5. the source checkout: the folder above this package, if it holds
   ``package.xml`` and ``config/`` (editable installs and plain checkouts;
   ``pip install -e`` installs no data files).

In a source checkout the "share directory" is the repository root, which has
the same ``package.xml`` and ``config/`` as an installed share directory.

Pure Python on purpose: no rclpy, so the core and the CLI can use it without
ROS. ``ament_index_python`` is imported lazily and is optional.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys

PACKAGE_NAME = 'exca_funnel_control'
SHARE_ENV_VAR = 'EXCA_FUNNEL_CONTROL_SHARE'
URDF_NAME = 'excavator.urdf'

_PACKAGE_DIR = Path(__file__).resolve().parents[1]   # exca_funnel_control/


def _ament_share_dir() -> tuple[Path | None, str]:
    """Return (share dir or None, what was searched) from the ament index."""
    try:
        from ament_index_python.packages import (
            get_package_share_directory,
            PackageNotFoundError,
        )
    except ImportError:
        return None, 'ament index: ament_index_python is not importable'
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '')
    where = f'ament index: AMENT_PREFIX_PATH={prefixes!r}'
    try:
        # print_warning=False: a prefix without the share folder is reported
        # in our own error message instead of a stray warning.
        return Path(get_package_share_directory(PACKAGE_NAME, print_warning=False)), where
    except (PackageNotFoundError, OSError, ValueError):
        # OSError: AMENT_PREFIX_PATH unset or empty.
        return None, where


def _import_prefix_share_dirs() -> list[Path]:
    """Return share dirs implied by where this package was imported from."""
    parent = _PACKAGE_DIR.parent
    # pip --target T: T/exca_funnel_control and T/share/exca_funnel_control.
    candidates = [parent / 'share' / PACKAGE_NAME]
    if parent.name in ('site-packages', 'dist-packages'):
        # <prefix>/lib/pythonX.Y/site-packages (or lib/python3/dist-packages).
        candidates.insert(0, parent.parents[2] / 'share' / PACKAGE_NAME)
    return candidates


def _source_checkout() -> Path:
    """Return the folder above this package (the repository root in a checkout)."""
    return _PACKAGE_DIR.parent


def _is_source_checkout(root: Path) -> bool:
    return (root / 'package.xml').is_file() and (root / 'config').is_dir()


def share_dir() -> Path:
    """Return the share directory of exca_funnel_control.

    Returns
    -------
    pathlib.Path
        The first existing directory in the search order of the module
        docstring; it holds ``package.xml`` and ``config/``.

    Raises
    ------
    FileNotFoundError
        If ``$EXCA_FUNNEL_CONTROL_SHARE`` is set to something that is not a
        directory, or if no candidate exists; the message lists every place
        searched.
    """
    searched: list[str] = []

    override = os.environ.get(SHARE_ENV_VAR, '')
    if override:
        path = Path(override).expanduser()
        if path.is_dir():
            return path
        raise FileNotFoundError(
            f'{SHARE_ENV_VAR}={override!r} is not a directory; unset it to '
            'search the ament index, the install prefix and the source checkout')
    searched.append(f'${SHARE_ENV_VAR}: not set')

    ament_dir, where = _ament_share_dir()
    if ament_dir is not None and ament_dir.is_dir():
        return ament_dir
    searched.append(where + (f' -> {ament_dir} (missing)' if ament_dir else ''))

    for path in _import_prefix_share_dirs():
        if path.is_dir():
            return path
        searched.append(f'install prefix of this module: {path}')

    path = Path(sys.prefix) / 'share' / PACKAGE_NAME
    if path.is_dir():
        return path
    searched.append(f'sys.prefix: {path}')

    root = _source_checkout()
    if _is_source_checkout(root):
        return root
    searched.append(f'source checkout: {root} (needs package.xml and config/)')

    raise FileNotFoundError(
        f'cannot find the share directory of {PACKAGE_NAME}; searched:\n  '
        + '\n  '.join(searched))


def config_path(name: str) -> Path:
    """Return the path of ``config/<name>`` in the share directory.

    Parameters
    ----------
    name : str
        File name relative to ``config/``, e.g. ``'excavator.urdf'`` or
        ``'scenarios/step.yaml'``.

    Returns
    -------
    pathlib.Path
        Path of an existing file or directory.

    Raises
    ------
    ValueError
        If ``name`` is absolute or climbs out of ``config/`` with ``..``.
    FileNotFoundError
        If the share directory is not found, or lacks ``config/<name>``.
    """
    rel = Path(name)
    if rel.is_absolute() or '..' in rel.parts or not rel.parts:
        raise ValueError(
            f'config file name must be relative to config/ without "..": {name!r}')
    base = share_dir()
    path = base / 'config' / rel
    if not path.exists():
        raise FileNotFoundError(
            f'{path} does not exist (share directory {base} was chosen; set '
            f'{SHARE_ENV_VAR} to use another)')
    return path


def urdf_path() -> Path:
    """Return the path of the excavator URDF, ``config/excavator.urdf``."""
    return config_path(URDF_NAME)
