"""Packaging: where resources.py finds config/, and what colcon and pip install.

The lookup tests run in-process against the checkout. The install tests
build the package for real from a copy of the checkout (so nothing is written
into the working tree) and check the layout that ``ros2 run`` and a pip user
rely on (interfaces.md, "Package and executables"), then run the installed
``exca_eval`` and ``resources.share_dir()`` from outside the repository.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from exca_funnel_control import resources

REPO = Path(__file__).resolve().parents[1]
PKG = 'exca_funnel_control'
EXECUTABLES = ('funnel_controller', 'plant_sim', 'exca_eval')
TIMEOUT_S = 300  # hard cap per command; a build takes a few seconds here

# Top-level entries of the checkout that are not part of the package source.
_NOT_SOURCE = {'build', 'install', 'log'}

# Prints what the installed package resolves, as JSON, from any cwd.
_PROBE = (
    'import json, exca_funnel_control as p, exca_funnel_control.resources as r; '
    'print(json.dumps({"module": p.__file__, "share": str(r.share_dir()), '
    '"urdf": str(r.urdf_path())}))'
)


# ---------------------------------------------------------------- helpers --

def _clean_env() -> dict[str, str]:
    """Return os.environ without variables that would steer the lookup."""
    env = dict(os.environ)
    for name in (resources.SHARE_ENV_VAR, 'PYTHONPATH', 'COLCON_PREFIX_PATH'):
        env.pop(name, None)
    env['PIP_DISABLE_PIP_VERSION_CHECK'] = '1'
    return env


def _run(argv: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True,
        timeout=TIMEOUT_S, check=False)
    assert proc.returncode == 0, (
        f'{argv} exited {proc.returncode}\n--- stdout\n{proc.stdout}\n--- stderr\n{proc.stderr}')
    return proc


def _copy_checkout(dst: Path) -> Path:
    """Copy the package source (no venv, VCS or build output) to dst."""
    def ignore(folder: str, names: list[str]) -> set[str]:
        skipped = {n for n in names if n == '__pycache__' or n.endswith('.egg-info')}
        if Path(folder) == REPO:
            skipped |= {n for n in names if n.startswith('.') or n in _NOT_SOURCE}
        return skipped

    shutil.copytree(REPO, dst, ignore=ignore, symlinks=True)
    return dst


def _config_files(config_dir: Path) -> set[str]:
    """Relative paths of the files setup.py installs from a config/ folder."""
    return {
        p.relative_to(config_dir).as_posix()
        for p in config_dir.rglob('*')
        if p.is_file()
        and not any(part.startswith('.') or part == '__pycache__'
                    for part in p.relative_to(config_dir).parts)
        and not p.name.endswith(('~', '.pyc', '.swp'))
    }


def _site_packages(prefix: Path) -> Path:
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert len(found) == 1, f'expected one site-packages under {prefix}, found {found}'
    return found[0]


def _installed_here(cwd: Path, env: dict[str, str]) -> str:
    """Describe the package's install in this interpreter's environment."""
    code = ('import importlib.metadata as m\n'
            'try:\n    d = m.distribution("exca_funnel_control")\n'
            'except m.PackageNotFoundError:\n    print("none")\n'
            'else:\n    print(d.version, d.locate_file(""))')
    return _run([sys.executable, '-c', code], cwd, env).stdout


def _probe(argv_prefix: list[str], cwd: Path, env: dict[str, str]) -> dict[str, str]:
    out = _run([*argv_prefix, sys.executable, '-c', _PROBE], cwd, env).stdout
    return json.loads(out.strip().splitlines()[-1])


# ------------------------------------------------------ lookup, in-process --

@pytest.fixture
def no_installed_copy(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Hide every installed copy, so only the source checkout can be found."""
    monkeypatch.delenv(resources.SHARE_ENV_VAR, raising=False)
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    monkeypatch.setattr(sys, 'prefix', str(tmp_path / 'empty_prefix'))


def _make_share(share: Path) -> Path:
    (share / 'config' / 'scenarios').mkdir(parents=True)
    (share / 'package.xml').write_text('<package format="3"/>\n')
    (share / 'config' / 'excavator.urdf').write_text('<robot name="fake"/>\n')
    (share / 'config' / 'scenarios' / 'step.yaml').write_text('a: 1\n')
    return share


def test_resources_imported_from_this_checkout() -> None:
    # Otherwise the source-checkout tests below would test another copy.
    assert Path(resources.__file__).resolve().parent == REPO / PKG


def test_source_checkout_found(no_installed_copy: None) -> None:
    assert resources.share_dir() == REPO
    urdf = resources.urdf_path()
    assert urdf == REPO / 'config' / 'excavator.urdf'
    assert '<robot' in urdf.read_text()
    assert resources.config_path('scenarios') == REPO / 'config' / 'scenarios'


def test_source_checkout_found_without_ament_index(
        no_installed_copy: None, monkeypatch: pytest.MonkeyPatch) -> None:
    # A None entry in sys.modules makes the import raise ImportError.
    monkeypatch.setitem(sys.modules, 'ament_index_python.packages', None)
    assert resources.share_dir() == REPO


def test_env_var_overrides_everything(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    share = _make_share(tmp_path / 'share' / PKG)
    monkeypatch.setenv(resources.SHARE_ENV_VAR, str(share))
    assert resources.share_dir() == share
    assert resources.urdf_path() == share / 'config' / 'excavator.urdf'
    assert resources.config_path('scenarios/step.yaml').read_text() == 'a: 1\n'


def test_env_var_naming_no_directory_is_an_error(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    missing = tmp_path / 'nowhere'
    monkeypatch.setenv(resources.SHARE_ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match=resources.SHARE_ENV_VAR) as info:
        resources.share_dir()
    assert str(missing) in str(info.value)


def test_ament_index_found(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    prefix = tmp_path / 'prefix'
    share = _make_share(prefix / 'share' / PKG)
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG
    marker.parent.mkdir(parents=True)
    marker.touch()
    monkeypatch.delenv(resources.SHARE_ENV_VAR, raising=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([str(prefix), sys.prefix]))
    assert resources.share_dir() == share
    assert resources.urdf_path().read_text() == '<robot name="fake"/>\n'


def test_missing_config_file_names_the_path(no_installed_copy: None) -> None:
    with pytest.raises(FileNotFoundError) as info:
        resources.config_path('no_such_file.yaml')
    assert str(REPO / 'config' / 'no_such_file.yaml') in str(info.value)


@pytest.mark.parametrize(
    'name', ['/etc/hostname', '../package.xml', 'scenarios/../../setup.py', ''])
def test_config_name_must_stay_inside_config(name: str) -> None:
    with pytest.raises(ValueError, match='relative to config/'):
        resources.config_path(name)


def test_nothing_found_lists_every_place(
        no_installed_copy: None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # Pretend the package was imported from a folder that is no checkout.
    monkeypatch.setattr(resources, '_PACKAGE_DIR', tmp_path / 'lonely' / PKG)
    with pytest.raises(FileNotFoundError) as info:
        resources.share_dir()
    message = str(info.value)
    for place in (resources.SHARE_ENV_VAR, 'ament index', 'install prefix',
                  'sys.prefix', 'source checkout', str(tmp_path / 'lonely')):
        assert place in message, message


# ------------------------------------------------------------ colcon build --

@pytest.fixture(scope='module')
def colcon_ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build a copy of the checkout with `colcon build`; return the workspace."""
    colcon = Path(sys.executable).with_name('colcon')
    if not colcon.exists():
        colcon = Path(shutil.which('colcon') or 'colcon')
    ws = tmp_path_factory.mktemp('colcon_ws')
    _copy_checkout(ws / 'src' / PKG)
    env = _clean_env()
    env['COLCON_HOME'] = str(ws / 'colcon_home')  # no user defaults.yaml
    _run([str(colcon), '--log-base', str(ws / 'log'), 'build', '--base-paths', 'src',
          '--event-handlers', 'console_direct-'], ws, env)
    return ws


def _in_install(ws: Path) -> tuple[list[str], dict[str, str]]:
    """Return (command prefix, env) that run a command in the install's environment."""
    env = _clean_env()
    setup_sh = ws / 'install' / 'setup.sh'
    if setup_sh.is_file():
        return ['bash', '-c', '. "$0" && exec "$@"', str(setup_sh)], env
    prefix = ws / 'install' / PKG
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(
        p for p in (str(prefix), env.get('AMENT_PREFIX_PATH', '')) if p)
    env['PYTHONPATH'] = str(_site_packages(prefix))
    return [], env


@pytest.mark.slow
def test_colcon_install_layout(colcon_ws: Path) -> None:
    prefix = colcon_ws / 'install' / PKG
    for exe in EXECUTABLES:
        path = prefix / 'lib' / PKG / exe
        assert path.is_file() and os.access(path, os.X_OK), f'{path} is not an executable'
        assert not (prefix / 'bin' / exe).exists(), 'ros2 run looks in lib/<pkg>, not bin/'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').read_bytes() == (REPO / 'package.xml').read_bytes()
    assert (share / 'config' / 'excavator.urdf').is_file()
    # Every shipped config file, subfolders (config/scenarios/...) kept.
    missing = _config_files(REPO / 'config') - _config_files(share / 'config')
    assert not missing, f'not installed: {sorted(missing)}'
    for package in (PKG, 'exca_plant_sim', f'{PKG}/controllers'):
        assert (_site_packages(prefix) / package / '__init__.py').is_file()


@pytest.mark.slow
def test_colcon_installed_exca_eval_runs(colcon_ws: Path, tmp_path: Path) -> None:
    argv_prefix, env = _in_install(colcon_ws)
    exe = colcon_ws / 'install' / PKG / 'lib' / PKG / 'exca_eval'
    proc = _run([*argv_prefix, str(exe), '--help'], tmp_path, env)
    assert 'usage' in proc.stdout.lower()


@pytest.mark.slow
def test_colcon_install_resolves_its_own_share(colcon_ws: Path, tmp_path: Path) -> None:
    prefix = colcon_ws / 'install' / PKG
    share = prefix / 'share' / PKG
    # As `ros2 run` sees it: install sourced, lookup through the ament index.
    argv_prefix, env = _in_install(colcon_ws)
    found = _probe(argv_prefix, tmp_path, env)
    assert Path(found['module']).is_relative_to(prefix), found
    assert Path(found['share']) == share
    assert Path(found['urdf']) == share / 'config' / 'excavator.urdf'
    # PYTHONPATH alone, the install not in AMENT_PREFIX_PATH: the lookup
    # derives the share dir from where the package was imported.
    env = _clean_env()
    env['PYTHONPATH'] = str(_site_packages(prefix))
    found = _probe([], tmp_path, env)
    assert Path(found['module']).is_relative_to(prefix), found
    assert Path(found['share']) == share


# ------------------------------------------------------------- pip install --

@pytest.mark.slow
def test_pip_install_layout_and_scripts(tmp_path: Path) -> None:
    src = _copy_checkout(tmp_path / 'src')
    prefix = tmp_path / 'prefix'
    env = _clean_env()
    before = _installed_here(tmp_path, env)
    # --ignore-installed: with --prefix alone pip would first uninstall the
    # copy installed in this venv (the developer's editable install).
    _run([sys.executable, '-m', 'pip', 'install', '-q', '--no-deps', '--no-build-isolation',
          '--no-index', '--ignore-installed', '--prefix', str(prefix), str(src)], tmp_path, env)
    assert _installed_here(tmp_path, env) == before, 'the venv install was touched'

    # Console scripts in the scheme's scripts folder (a venv's bin/, on PATH);
    # setup.cfg's lib/exca_funnel_control applies to colcon only.
    for exe in EXECUTABLES:
        assert os.access(prefix / 'bin' / exe, os.X_OK), f'no bin/{exe}'
    assert not (prefix / 'lib' / PKG).exists()
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    missing = _config_files(REPO / 'config') - _config_files(share / 'config')
    assert not missing, f'not installed: {sorted(missing)}'

    env['PYTHONPATH'] = str(_site_packages(prefix))
    env['PATH'] = os.pathsep.join([str(prefix / 'bin'), env.get('PATH', '')])
    env.pop('AMENT_PREFIX_PATH', None)
    proc = _run(['exca_eval', '--help'], tmp_path, env)
    assert 'usage' in proc.stdout.lower()
    found = _probe([], tmp_path, env)
    assert Path(found['module']).is_relative_to(prefix), found
    assert Path(found['share']) == share
