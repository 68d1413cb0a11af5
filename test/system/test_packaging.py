# SPDX-License-Identifier: Apache-2.0
"""Packaging: where resources.py finds config/, and what colcon and pip install.

The lookup tests run in-process against the checkout. The install tests
build the package for real from a copy of the checkout (so nothing is written
into the working tree) and check the layout that ``ros2 run`` and a pip user
rely on (interfaces.md, "Package and executables"), then run the installed
``exca_eval`` and ``resources.share_dir()`` from outside the repository.
"""

from __future__ import annotations

import functools
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from exca_funnel_control.model import resources

REPO = Path(__file__).resolve().parents[2]
PKG = 'exca_funnel_control'
EXECUTABLES = ('funnel_controller', 'plant_sim', 'exca_eval')
TIMEOUT_S = 300  # hard cap per command; a build takes a few seconds here

# Top-level entries of the checkout that are not part of the package source.
_NOT_SOURCE = {'build', 'install', 'log'}

# Prints what the installed package resolves, as JSON, from any cwd.
_PROBE = (
    'import json, exca_funnel_control as p, exca_funnel_control.model.resources as r; '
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
    assert Path(resources.__file__).resolve().parent == REPO / PKG / 'model'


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
    # `ros2 launch exca_funnel_control <file>` and the RViz config.
    for folder in ('launch', 'rviz'):
        missing = _config_files(REPO / folder) - _config_files(share / folder)
        assert not missing, f'not installed: {sorted(missing)}'
    assert {'sim.launch.py', 'bench.launch.py'} <= _config_files(share / 'launch')
    subpackages = [str(p.parent.relative_to(REPO)) for p in (REPO / PKG).glob('*/__init__.py')]
    assert len(subpackages) >= 7                       # model, control, ..., testing
    for package in (PKG, 'exca_plant_sim', *subpackages):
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
    for folder in ('launch', 'rviz'):
        missing = _config_files(REPO / folder) - _config_files(share / folder)
        assert not missing, f'not installed: {sorted(missing)}'

    env['PYTHONPATH'] = str(_site_packages(prefix))
    env['PATH'] = os.pathsep.join([str(prefix / 'bin'), env.get('PATH', '')])
    env.pop('AMENT_PREFIX_PATH', None)
    proc = _run(['exca_eval', '--help'], tmp_path, env)
    assert 'usage' in proc.stdout.lower()
    found = _probe([], tmp_path, env)
    assert Path(found['module']).is_relative_to(prefix), found
    assert Path(found['share']) == share


# ------------------------------------------------- dependencies and licence --

#: Import name -> rosdep key, where they differ (python3-* keys: rosdistro's
#: rosdep/python.yaml; ROS packages: their own names).
_ROSDEP_KEY = {
    'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
    'tqdm': 'python3-tqdm', 'psutil': 'python3-psutil', 'rosbags': 'python3-rosbags-pip',
    'pinocchio': 'pinocchio', 'numba': 'python3-numba',
}
#: Imported only by optional features: setup.py's extras, not package.xml.
_OPTIONAL_IMPORTS = {'dask': 'dask', 'distributed': 'dask'}
#: requirements.txt entries that no source imports, and why they are there.
_TOOLS = {
    'ros-jazzy-rclpy': 'rclpy itself', 'ros-jazzy-common-interfaces': 'the message packages',
    'ros-jazzy-rmw-fastrtps-cpp': 'the RMW rclpy loads', 'pin': 'imported as pinocchio',
    'PyYAML': 'imported as yaml', 'distributed': 'imported as dask.distributed',
    'hypothesis': 'test', 'pytest': 'test', 'pytest-xdist': 'test (a pytest plugin)',
    'pytest-rerunfailures': 'test (a pytest plugin)',
    'ruff': 'linter',
    'colcon-core': 'build', 'colcon-ros': 'build', 'colcon-python-setup-py': 'build',
    'setuptools': 'build', 'wheel': 'build',
}


@functools.cache
def _imports_of(file: Path) -> frozenset[str]:
    """Top-level names of every module ``file`` imports (lazy imports too)."""
    import ast
    names: set[str] = set()
    for node in ast.walk(ast.parse(file.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            names.update(a.name.split('.')[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return frozenset(names)


def _imported_top_modules(folders: list[Path]) -> set[str]:
    """Top-level names of every module imported anywhere under ``folders``."""
    return set().union(*(_imports_of(f) for folder in folders for f in folder.rglob('*.py')))


def _package_xml() -> tuple[str, dict[str, set[str]]]:
    """Return (license, {dependency tag: names}) of package.xml."""
    import xml.etree.ElementTree as ET
    root = ET.parse(REPO / 'package.xml').getroot()
    deps: dict[str, set[str]] = {}
    for tag in ('depend', 'exec_depend', 'test_depend', 'build_depend'):
        deps[tag] = {e.text.strip() for e in root.findall(tag)}
    return root.findtext('license').strip(), deps


def _setup_py_keywords() -> dict[str, object]:
    """Return the literal keyword arguments of setup() in setup.py (by ast; nothing runs)."""
    import ast
    tree = ast.parse((REPO / 'setup.py').read_text(encoding='utf-8'))
    call = next(n for n in ast.walk(tree)
                if isinstance(n, ast.Call) and getattr(n.func, 'id', '') == 'setup')
    out: dict[str, object] = {}
    for kw in call.keywords:
        try:
            out[kw.arg] = ast.literal_eval(kw.value)
        except ValueError:
            pass  # computed (data_files, packages)
    return out


def _console_scripts() -> set[str]:
    scripts = _setup_py_keywords()['entry_points']['console_scripts']
    return {line.split('=')[0].strip() for line in scripts}


def test_package_xml_declares_every_library_the_package_imports() -> None:
    # The bug of issue 14: rcl_interfaces, tqdm, psutil and rosbags were imported but
    # not declared, so a rosdep-installed machine failed on `exca_eval demo`.
    _, deps = _package_xml()
    declared = deps['depend'] | deps['exec_depend']
    imported = _imported_top_modules([REPO / PKG, REPO / 'exca_plant_sim'])
    own = {PKG, 'exca_plant_sim'}
    third_party = imported - set(sys.stdlib_module_names) - own - {'__future__'}
    missing = {name for name in third_party - set(_OPTIONAL_IMPORTS)
               if _ROSDEP_KEY.get(name, name) not in declared}
    assert not missing, f'imported but not in package.xml: {sorted(missing)}'
    assert {'rclpy', 'rcl_interfaces', 'python3-tqdm', 'python3-psutil',
            'python3-rosbags-pip'} <= declared
    # The launch files' packages and the test runner.
    assert {'launch', 'launch_ros', 'robot_state_publisher', 'rviz2'} <= declared
    assert 'python3-pytest' in deps['test_depend']
    # Optional imports are extras, not hard dependencies.
    extras = _setup_py_keywords()['extras_require']
    for module, extra in _OPTIONAL_IMPORTS.items():
        assert module in extras[extra]
        assert _ROSDEP_KEY.get(module, module) not in declared


def test_every_requirement_is_imported_or_a_tool() -> None:
    imported = _imported_top_modules(
        [REPO / PKG, REPO / 'exca_plant_sim', REPO / 'test', REPO / 'scripts'])
    lines = (REPO / 'requirements.txt').read_text(encoding='utf-8').splitlines()
    names = [line.split('#')[0].split('==')[0].split('<')[0].strip() for line in lines]
    unused = {n for n in names if n and n not in _TOOLS
              and n.replace('-', '_') not in imported}
    assert not unused, f'in requirements.txt, never imported: {sorted(unused)}'
    assert 'mcap-ros2-support' not in names
    pins = (REPO / 'constraints.txt').read_text(encoding='utf-8')
    assert 'mcap-ros2-support' not in pins
    ruff_pin = next(line for line in lines if line.startswith('ruff=='))
    assert ruff_pin in pins.splitlines(), 'ruff pinned alike in both files'


def test_license_file_and_declarations_agree() -> None:
    license_tag, _ = _package_xml()
    assert license_tag == 'Apache-2.0'
    assert _setup_py_keywords()['license'] == 'Apache-2.0'
    text = (REPO / 'LICENSE').read_text(encoding='utf-8')
    head = ' '.join(text.split()[:6])
    assert head == 'Apache License Version 2.0, January 2004', head
    assert 'END OF TERMS AND CONDITIONS' in text


# ------------------------------------------------------------ SPDX headers --

def _spdx_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        'spdx_headers', REPO / 'scripts' / 'spdx_headers.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_SPDX = '# SPDX-License-Identifier: Apache-2.0'


@pytest.mark.parametrize('before, after', [
    ('"""Doc."""\nx = 1\n', f'{_SPDX}\n"""Doc."""\nx = 1\n'),
    ('', f'{_SPDX}\n'),
    ('#!/usr/bin/env python3\nprint(1)\n', f'#!/usr/bin/env python3\n{_SPDX}\nprint(1)\n'),
    ('#!/usr/bin/env python3', f'#!/usr/bin/env python3\n{_SPDX}\n'),
    ('#!/usr/bin/python\n# -*- coding: latin-1 -*-\nx = 1\n',
     f'#!/usr/bin/python\n# -*- coding: latin-1 -*-\n{_SPDX}\nx = 1\n'),
    ('# coding=utf-8\nx = 1\n', f'# coding=utf-8\n{_SPDX}\nx = 1\n'),
    ('"""Doc."""\r\nx = 1\r\n', f'{_SPDX}\r\n"""Doc."""\r\nx = 1\r\n'),
])
def test_spdx_header_goes_after_shebang_and_encoding(before: str, after: str) -> None:
    spdx = _spdx_module()
    assert spdx.with_header(before) == after
    assert spdx.license_of(after) == 'Apache-2.0'
    assert spdx.license_of(before) is None


def test_spdx_header_keeps_the_docstring_and_encoding(tmp_path: Path) -> None:
    import ast
    import tokenize
    spdx = _spdx_module()
    file = tmp_path / 'mod.py'
    file.write_bytes(b'#!/usr/bin/env python3\n# -*- coding: latin-1 -*-\n'
                     b'"""Caf\xe9."""\nfrom __future__ import annotations\n')
    assert spdx.run([file], check=False, out=open(os.devnull, 'w')) == 0
    with open(file, 'rb') as fh:
        assert tokenize.detect_encoding(fh.readline)[0] == 'iso-8859-1'
    text = file.read_text(encoding='latin-1')
    assert ast.get_docstring(ast.parse(text)) == 'Café.'
    assert text.splitlines()[2] == _SPDX


def test_spdx_check_mode_and_fix_on_a_tree(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spdx = _spdx_module()
    (tmp_path / 'pkg').mkdir()
    (tmp_path / 'pkg' / 'a.py').write_text('x = 1\n')
    (tmp_path / 'pkg' / 'b.py').write_text(f'{_SPDX}\ny = 2\n')
    (tmp_path / 'pkg' / 'c.py').write_text('# SPDX-License-Identifier: MIT\nz = 3\n')
    for skipped in ('.venv', 'build', '__pycache__'):
        (tmp_path / skipped).mkdir()
        (tmp_path / skipped / 'x.py').write_text('w = 0\n')
    files = spdx.python_files([tmp_path])  # no git repository here: a walk
    assert [f.relative_to(tmp_path).as_posix() for f in files] == [
        'pkg/a.py', 'pkg/b.py', 'pkg/c.py']

    assert spdx.main(['--check', str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert 'missing: ' in out and 'a.py' in out and 'other license: ' in out
    assert (tmp_path / 'pkg' / 'a.py').read_text() == 'x = 1\n'   # --check changes nothing

    assert spdx.main([str(tmp_path)]) == 1          # the MIT file is left, and reported
    assert (tmp_path / 'pkg' / 'a.py').read_text() == f'{_SPDX}\nx = 1\n'
    assert (tmp_path / 'pkg' / 'b.py').read_text() == f'{_SPDX}\ny = 2\n'   # not twice
    assert (tmp_path / 'pkg' / 'c.py').read_text().startswith('# SPDX-License-Identifier: MIT')
    (tmp_path / 'pkg' / 'c.py').unlink()
    capsys.readouterr()
    assert spdx.main(['--check', str(tmp_path)]) == 0
    assert spdx.main([str(tmp_path)]) == 0          # idempotent
    assert capsys.readouterr().out == ''


def test_spdx_takes_git_tracked_files_only(tmp_path: Path) -> None:
    if shutil.which('git') is None:
        pytest.skip('git is not installed')
    spdx = _spdx_module()
    env = _clean_env()
    _run(['git', 'init', '-q'], tmp_path, env)
    (tmp_path / 'tracked.py').write_text('a = 1\n')
    (tmp_path / 'untracked.py').write_text('b = 1\n')
    _run(['git', 'add', 'tracked.py'], tmp_path, env)
    assert spdx.python_files([tmp_path]) == [tmp_path / 'tracked.py']


# ----------------------------------------------------------------- ruff --

def _ruff(tmp_path: Path, source: str) -> set[str]:
    """Rule codes ruff (with the repository's ruff.toml) reports for ``source``."""
    ruff = Path(sys.executable).with_name('ruff')
    assert ruff.exists(), 'ruff is pinned in requirements.txt: run scripts/bootstrap.sh'
    file = tmp_path / 'sample.py'
    file.write_text(source)
    proc = subprocess.run(
        [str(ruff), 'check', '--config', str(REPO / 'ruff.toml'), '--no-cache',
         '--output-format', 'json', str(file)],
        capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode in (0, 1), proc.stderr
    return {item['code'] for item in json.loads(proc.stdout)}


def test_ruff_flags_what_ament_flake8_and_pep257_flag(tmp_path: Path) -> None:
    # Clean under ament_flake8 + ament_pep257: 99 columns, single quotes, no docstrings
    # required (D100-D107 ignored), google import order.
    clean = ('import os\n\nimport numpy as np\n\n'
             'from exca_funnel_control.model import params\n\n\n'
             f"def f(x):\n    return [os.sep, np.pi, params, 'a{'b' * 57}', x]\n")
    assert max(len(line) for line in clean.splitlines()) == 99
    assert _ruff(tmp_path, clean) == set()
    # Each of these is an ament_flake8 or ament_pep257 error.
    assert _ruff(tmp_path, clean.replace("'a", "'aa")) == {'E501'}   # 100 columns
    assert _ruff(tmp_path, 'x = "a"\n') == {'Q000'}                   # flake8-quotes
    assert _ruff(tmp_path, 'def f():\n    """no period"""\n') == {'D400', 'D403'}
    assert _ruff(tmp_path, 'x=1\n') == {'E225'}                       # pycodestyle
    assert _ruff(tmp_path, 'def f(list):\n    return list\n') == {'A002'}
    assert _ruff(tmp_path, 'import os\n') == {'F401'}
    assert _ruff(tmp_path, 'x = list([1])\n') == {'C410'}            # flake8-comprehensions
    assert _ruff(tmp_path, 'x = 2*3\n') == set()     # E226: off in pycodestyle's defaults


def test_the_tree_is_clean_under_the_pinned_ruff() -> None:
    """``ruff check`` with ruff.toml over the whole checkout finds nothing (issue 14).

    The pinned ruff (requirements.txt) is the venv's; its version is checked against the pin so
    that the verdict does not move with whatever ruff happens to be installed. Files git ignores
    (.venv, build output) are skipped as ruff skips them by default.
    """
    ruff = Path(sys.executable).with_name('ruff')
    assert ruff.exists(), 'ruff is pinned in requirements.txt: run scripts/bootstrap.sh'
    pin = next(line for line in (REPO / 'requirements.txt').read_text(encoding='utf-8')
               .splitlines() if line.startswith('ruff=='))
    version = subprocess.run([str(ruff), '--version'], capture_output=True, text=True,
                             timeout=60, check=True).stdout.split()[-1]
    assert f'ruff=={version}' == pin, f'ruff {version} runs, requirements.txt pins {pin}'
    proc = subprocess.run(
        [str(ruff), 'check', '--config', str(REPO / 'ruff.toml'), '--no-cache',
         '--output-format', 'concise', str(REPO)],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, f'ruff check . (ruff.toml) finds:\n{proc.stdout}{proc.stderr}'


# ---------------------------------------------------------- launch files --

LAUNCH_FILES = ('sim.launch.py', 'bench.launch.py')


def _launch_tree(name: str):
    import ast
    return ast.parse((REPO / 'launch' / name).read_text(encoding='utf-8'))


def _module_constants(tree) -> dict[str, object]:
    import ast
    out = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                and isinstance(node.targets[0], ast.Name):
            try:
                out[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    return out


def _launch_names(name: str) -> dict[str, object]:
    """Return what a launch file names, by ast (nothing is imported).

    Its nodes (package, executable, parameter names), package-share files, packages
    and module-level constants.
    """
    import ast
    tree = _launch_tree(name)
    consts = _module_constants(tree)

    def value(node):
        if isinstance(node, ast.Name) and node.id in consts:
            return consts[node.id]
        return ast.literal_eval(node)

    def call_name(node) -> str:
        return getattr(node.func, 'id', getattr(node.func, 'attr', ''))

    # name -> constant keys of the dict literal assigned to it (per launch file)
    dict_vars: dict[str, set[str]] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict):
            keys = {k.value for k in node.value.keys if isinstance(k, ast.Constant)}
            for target in node.targets:
                if isinstance(target, ast.Name):
                    dict_vars.setdefault(target.id, set()).update(keys)
    nodes, files, packages = [], [], set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        kw = {k.arg: k.value for k in node.keywords}
        if call_name(node) == 'Node':
            params: set[str] = set()
            for item in getattr(kw.get('parameters'), 'elts', []):
                if isinstance(item, ast.Dict):
                    params |= {k.value for k in item.keys if isinstance(k, ast.Constant)}
                elif isinstance(item, ast.Name):
                    params |= dict_vars.get(item.id, set())
            nodes.append((value(kw['package']), value(kw['executable']), params))
            packages.add(value(kw['package']))
        elif call_name(node) == 'FindPackageShare':
            packages.add(value(node.args[0]))
        elif call_name(node) == 'PathJoinSubstitution':
            parts = node.args[0].elts
            if isinstance(parts[0], ast.Call) and call_name(parts[0]) == 'FindPackageShare':
                files.append((value(parts[0].args[0]), [value(p) for p in parts[1:]]))
    return {'nodes': nodes, 'files': files, 'packages': packages, 'consts': consts}


def _declared_parameters(ros_context) -> dict[str, dict[str, str]]:
    """Return executable -> {parameter: ROS type} of the two nodes, made in-process."""
    from rcl_interfaces.msg import ParameterType

    from exca_funnel_control.ros.controller_node import FunnelControllerNode
    from exca_plant_sim.plant_node import PlantSimNode
    kinds = {ParameterType.PARAMETER_BOOL: 'bool', ParameterType.PARAMETER_INTEGER: 'integer',
             ParameterType.PARAMETER_DOUBLE: 'double', ParameterType.PARAMETER_STRING: 'string',
             ParameterType.PARAMETER_STRING_ARRAY: 'string[]',
             ParameterType.PARAMETER_DOUBLE_ARRAY: 'double[]',
             ParameterType.PARAMETER_INTEGER_ARRAY: 'integer[]',
             ParameterType.PARAMETER_BOOL_ARRAY: 'bool[]'}
    out = {}
    for exe, cls in (('plant_sim', PlantSimNode), ('funnel_controller', FunnelControllerNode)):
        node = cls(context=ros_context)
        try:
            names = node.list_parameters([], 0).names
            out[exe] = {n: kinds.get(d.type, '?')
                        for n, d in zip(names, node.describe_parameters(names))}
        finally:
            node.destroy_node()
    return out


@pytest.fixture(scope='module')
def declared_parameters() -> dict[str, dict[str, str]]:
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        return _declared_parameters(context)
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('name', LAUNCH_FILES)
def test_launch_file_names_only_things_that_exist(
        name: str, declared_parameters: dict[str, dict[str, str]]) -> None:
    found = _launch_names(name)
    _, deps = _package_xml()
    for package in found['packages']:
        assert package == PKG or package in deps['exec_depend'], \
            f'{name}: {package} is not an exec_depend of package.xml'
    for package, parts in found['files']:
        assert package == PKG, parts
        assert (REPO / Path(*parts)).is_file(), f'{name}: no file {"/".join(parts)}'
        # ... and setup.py installs that folder into the share dir.
        assert parts[0] in ('config', 'launch', 'rviz')
    ours = [n for n in found['nodes'] if n[0] == PKG]
    assert ours, f"{name} starts none of the package's nodes"
    for _, exe, params in ours:
        assert exe in _console_scripts(), f'{name}: no executable {exe} in setup.py'
        if exe == 'funnel_controller':
            params |= set(found['consts'].get('CONTROLLER_PARAMETER_ARGS', {}))
        unknown = params - set(declared_parameters[exe])
        assert not unknown, f'{name}: {exe} declares no parameter {sorted(unknown)}'


def test_bench_launch_argument_types_are_the_node_declarations(
        declared_parameters: dict[str, dict[str, str]]) -> None:
    args = _launch_names('bench.launch.py')['consts']['CONTROLLER_PARAMETER_ARGS']
    declared = declared_parameters['funnel_controller']
    assert {name: kind for name, (kind, _) in args.items()} == \
        {name: declared[name] for name in args}
    # The bridge mapping and the machine and gains files are all launch arguments.
    assert {'joints', 'pressure_layout', 'valve_sign', 'valve_scale', 'stamp_source',
            'machine_file', 'estop_heartbeat_timeout', 'hardware_id'} <= set(args)


def test_sim_launch_wiring_is_the_demos() -> None:
    nodes = {exe: params for _, exe, params in _launch_names('sim.launch.py')['nodes']}
    assert {'plant_sim', 'funnel_controller', 'robot_state_publisher', 'rviz2'} == set(nodes)
    assert {'publish_clock', 'realtime_factor'} <= nodes['plant_sim']
    assert {'use_sim_time', 'autostart'} <= nodes['funnel_controller']
    tree = _launch_tree('sim.launch.py')
    import ast
    literal = {(k.value, v.value) for n in ast.walk(tree) if isinstance(n, ast.Dict)
               for k, v in zip(n.keys, n.values)
               if isinstance(k, ast.Constant) and isinstance(v, ast.Constant)}
    assert {('publish_clock', True), ('use_sim_time', True), ('autostart', True)} <= literal
    bench = _launch_tree('bench.launch.py')
    literal = {(k.value, v.value) for n in ast.walk(bench) if isinstance(n, ast.Dict)
               for k, v in zip(n.keys, n.values)
               if isinstance(k, ast.Constant) and isinstance(v, ast.Constant)}
    assert ('autostart', False) in literal, 'bench.launch.py must not arm the controller'


def _ros_launch_installed() -> bool:
    """Whether ROS 2's launch and launch_ros import.

    From the repository root, ``import launch`` alone finds this repository's launch/
    folder as a namespace package; the real one (a regular package) wins over it.
    """
    try:
        import launch
        import launch_ros
    except ImportError:
        return False
    return hasattr(launch, 'LaunchDescription') and hasattr(launch_ros, 'actions')


def _load_launch_module(name: str, monkeypatch: pytest.MonkeyPatch):
    """Import launch/<name>; where ``launch`` is missing, against inert stand-ins."""
    import importlib.util
    import types
    if not _ros_launch_installed():
        stub = type('Stub', (), {'__init__': lambda self, *a, **k: None})
        for module, attrs in {
                'launch': ['LaunchDescription'],
                'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction'],
                'launch.conditions': ['IfCondition'],
                'launch.substitutions': ['FileContent', 'LaunchConfiguration',
                                         'PathJoinSubstitution'],
                'launch_ros': [], 'launch_ros.actions': ['Node'],
                'launch_ros.parameter_descriptions': ['ParameterValue'],
                'launch_ros.substitutions': ['FindPackageShare']}.items():
            fake = types.ModuleType(module)
            for attr in attrs:
                setattr(fake, attr, stub)
            monkeypatch.setitem(sys.modules, module, fake)
    spec = importlib.util.spec_from_file_location(
        name.replace('.', '_'), REPO / 'launch' / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize('text, kind, expected', [
    ('[1, -1, 1]', 'integer[]', [1, -1, 1]),
    ('[1, 0.5, 2]', 'double[]', [1.0, 0.5, 2.0]),
    ('[boom, stick, tool]', 'string[]', ['boom', 'stick', 'tool']),
    ('0.25', 'double', 0.25),
    ('1', 'double', 1.0),
    ('receive', 'string', 'receive'),
    ('/x/y.yaml', 'string', '/x/y.yaml'),
])
def test_bench_launch_arguments_become_typed_parameters(
        text: str, kind: str, expected: object, monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _load_launch_module('bench.launch.py', monkeypatch)
    value = bench.typed('x', text, kind)
    assert value == expected and type(value) is type(expected)
    if isinstance(value, list):
        assert all(type(v) is type(e) for v, e in zip(value, expected))


def test_bench_launch_realtime_priority_becomes_a_chrt_prefix(
        monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _load_launch_module('bench.launch.py', monkeypatch)
    assert bench.realtime_prefix('0') is None
    assert bench.realtime_prefix('50') == 'chrt -f 50'
    for text in ('-1', '100', '1.5', 'high', 'true', '[50]'):
        with pytest.raises(ValueError, match='realtime_priority'):
            bench.realtime_prefix(text)


@pytest.mark.parametrize('text, kind', [
    ('[1, 0.5]', 'integer[]'), ('[]', 'double[]'), ('abc', 'double'), ('true', 'double'),
    ('[1, [2]]', 'double[]'), ('[a, b', 'string[]'), ('1', 'double[]'),
])
def test_bench_launch_refuses_a_mistyped_argument(
        text: str, kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    bench = _load_launch_module('bench.launch.py', monkeypatch)
    with pytest.raises(ValueError, match=r'launch argument x:='):
        bench.typed('x', text, kind)


def test_launch_files_build_their_nodes() -> None:
    """With ROS 2's launch installed: each file's description yields the nodes it names."""
    if not _ros_launch_installed():
        pytest.skip('ROS 2 launch/launch_ros are not installed (no PyPI wheel): this test '
                    'runs in a ROS install, with this package built and sourced')
    from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
    import launch
    import launch.actions
    from launch_ros.actions import Node
    from launch_ros.utilities import evaluate_parameters
    try:
        share = Path(get_package_share_directory(PKG))
    except PackageNotFoundError:
        pytest.skip(f'{PKG} is not in the ament index (build and source it)')
    for name in LAUNCH_FILES:
        spec_file = share / 'launch' / name
        assert spec_file.is_file(), f'{spec_file} not installed'
        module = _load_launch_module(name, pytest.MonkeyPatch())
        description = module.generate_launch_description()
        context = launch.LaunchContext()
        context.launch_configurations['rviz'] = 'true'
        nodes = {}
        for entity in description.entities:
            if isinstance(entity, launch.actions.DeclareLaunchArgument):
                entity.execute(context)
        for entity in description.entities:
            if isinstance(entity, launch.actions.OpaqueFunction):
                for action in entity.execute(context) or []:
                    assert isinstance(action, Node)
                    params = {}
                    for item in evaluate_parameters(context, action._Node__parameters):
                        if isinstance(item, dict):
                            params.update(item)
                        else:
                            assert Path(item).is_file(), item
                    nodes[action.node_executable] = params
        assert set(nodes) >= {'funnel_controller', 'robot_state_publisher', 'rviz2'}
        assert nodes['funnel_controller']['autostart'] is (name == 'sim.launch.py')
        assert '<robot name="exca_bench">' in nodes['robot_state_publisher']['robot_description']
        if name == 'sim.launch.py':
            assert nodes['plant_sim']['publish_clock'] is True
            assert nodes['funnel_controller']['use_sim_time'] is True


# ---------------------------------------------------------- URDF and RViz --

#: The dynamics of config/excavator.urdf (docs/model.md, Table 1), which the visuals
#: must leave as they are: link -> (mass kg, centre of mass m, iyy kg m^2 = ixx = izz).
_URDF_LINKS = {
    'boom_link': (86.6, (0.902029, 0.0, 0.222227), 28.0),
    'arm_link': (64.0, (0.477275, 0.0, 0.086219), 10.2),
    'bucket_link': (43.0, (0.182017, 0.0, -0.137309), 1.95),
}
#: joint -> (parent, child, origin xyz m, axis, (lower rad, upper rad, effort, velocity))
_URDF_JOINTS = {
    'boom_joint': ('base_link', 'boom_link', (0, 0, 0), (0, -1, 0), (-0.4, 1.2, 12000.0, 1.5)),
    'arm_joint': ('boom_link', 'arm_link', (1.806, 0, 0), (0, -1, 0),
                  (-2.8, -0.4, 9000.0, 1.5)),
    'bucket_joint': ('arm_link', 'bucket_link', (1.151, 0, 0), (0, -1, 0),
                     (-3.2, 0.6, 6000.0, 1.5)),
    'bucket_tip_joint': ('bucket_link', 'bucket_tip', (0.535, 0, 0), None, None),
}


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split())


def test_urdf_visuals_leave_the_dynamics_unchanged() -> None:
    import xml.etree.ElementTree as ET

    import numpy as np
    import pinocchio as pin
    path = REPO / 'config' / 'excavator.urdf'
    root = ET.parse(path).getroot()
    links = {link.get('name'): link for link in root.findall('link')}
    assert set(links) == {'base_link', 'bucket_tip', *_URDF_LINKS}
    for name, (mass, com, inertia) in _URDF_LINKS.items():
        inertial = links[name].find('inertial')
        assert float(inertial.find('mass').get('value')) == mass
        assert _floats(inertial.find('origin').get('xyz')) == com
        assert _floats(inertial.find('origin').get('rpy')) == (0, 0, 0)
        values = {k: float(v) for k, v in inertial.find('inertia').attrib.items()}
        assert values == {'ixx': inertia, 'iyy': inertia, 'izz': inertia,
                          'ixy': 0, 'ixz': 0, 'iyz': 0}
    for name in ('base_link', 'bucket_tip'):
        assert links[name].find('inertial') is None
    joints = {j.get('name'): j for j in root.findall('joint')}
    assert set(joints) == set(_URDF_JOINTS)
    for name, (parent, child, xyz, axis, limit) in _URDF_JOINTS.items():
        joint = joints[name]
        assert joint.find('parent').get('link') == parent
        assert joint.find('child').get('link') == child
        assert _floats(joint.find('origin').get('xyz')) == xyz
        assert _floats(joint.find('origin').get('rpy')) == (0, 0, 0)
        if axis is None:
            assert joint.get('type') == 'fixed'
            continue
        assert joint.get('type') == 'revolute'
        assert _floats(joint.find('axis').get('xyz')) == axis
        lim = joint.find('limit')
        assert tuple(float(lim.get(k)) for k in ('lower', 'upper', 'effort', 'velocity')) \
            == limit

    # Pinocchio reads the same rigid-body model (the visuals play no part in it).
    model = pin.buildModelFromUrdf(str(path))
    assert list(model.names)[1:] == ['boom_joint', 'arm_joint', 'bucket_joint']
    for i, (mass, com, inertia) in enumerate(_URDF_LINKS.values(), start=1):
        np.testing.assert_array_equal(model.inertias[i].mass, mass)
        np.testing.assert_allclose(model.inertias[i].lever, com, rtol=0, atol=1e-15)
        np.testing.assert_allclose(model.inertias[i].inertia, inertia * np.eye(3), atol=1e-12)
    for i, name in enumerate(('boom_joint', 'arm_joint', 'bucket_joint'), start=1):
        np.testing.assert_allclose(model.jointPlacements[i].translation, _URDF_JOINTS[name][2])
        lower, upper, effort, velocity = _URDF_JOINTS[name][4]
        assert (model.lowerPositionLimit[i - 1], model.upperPositionLimit[i - 1]) \
            == (lower, upper)


def test_every_urdf_link_has_a_visual() -> None:
    import xml.etree.ElementTree as ET

    import pinocchio as pin
    path = REPO / 'config' / 'excavator.urdf'
    root = ET.parse(path).getroot()
    materials = {m.get('name') for m in root.findall('material')}
    for link in root.findall('link'):
        visuals = link.findall('visual')
        assert visuals, f'link {link.get("name")} has no <visual>'
        for visual in visuals:
            assert visual.find('geometry')[0].tag in ('box', 'cylinder', 'sphere')
            assert visual.find('material').get('name') in materials
        assert link.find('collision') is None, 'visuals only: no collision geometry'
    model = pin.buildModelFromUrdf(str(path))
    geometry = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL)
    drawn = {model.frames[g.parentFrame].name for g in geometry.geometryObjects}
    assert drawn == {link.get('name') for link in root.findall('link')}


def test_rviz_config_shows_the_urdf_from_robot_state_publisher() -> None:
    import xml.etree.ElementTree as ET

    import yaml
    config = yaml.safe_load((REPO / 'rviz' / 'excavator.rviz').read_text(encoding='utf-8'))
    manager = config['Visualization Manager']
    displays = {d['Class']: d for d in manager['Displays']}
    model = displays['rviz_default_plugins/RobotModel']
    assert model['Enabled'] and model['Description Source'] == 'Topic'
    # robot_state_publisher publishes the URDF there, transient local.
    assert model['Description Topic']['Value'] == '/robot_description'
    assert model['Description Topic']['Durability Policy'] == 'Transient Local'
    assert displays['rviz_default_plugins/TF']['Enabled']
    root = ET.parse(REPO / 'config' / 'excavator.urdf').getroot()
    children = {j.find('child').get('link') for j in root.findall('joint')}
    (base,) = {link.get('name') for link in root.findall('link')} - children
    assert manager['Global Options']['Fixed Frame'] == base == 'base_link'


# ------------------------------------------------------ parameter files --

def _namespaced_parameters(params_file: Path, node_name: str, namespace: str,
                           node_class=None) -> dict[str, object]:
    """Parameters a node in ``namespace`` takes from ``params_file``."""
    import rclpy
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(params_file)])
    try:
        if node_class is None:
            node = Node(node_name, namespace=namespace, context=context,
                        automatically_declare_parameters_from_overrides=True)
        else:
            node = node_class(namespace=namespace, context=context)
        try:
            assert node.get_fully_qualified_name() == f'{namespace}/{node_name}'
            out = {}
            for name in node.list_parameters([], 0).names:
                try:
                    out[name] = node.get_parameter(name).value
                except ParameterUninitializedException:   # declared, no value (optional)
                    pass
            return out
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_a_namespaced_plant_takes_the_shipped_parameter_file(tmp_path: Path) -> None:
    from exca_plant_sim.plant_node import PlantSimNode
    text = (REPO / 'config' / 'plant_sim.yaml').read_text(encoding='utf-8')
    assert '\n/**/plant_sim:\n' in text
    # The shipped file with values the node's defaults do not have, same key form.
    changed = text.replace('    seed: 0 ', '    seed: 7 ').replace(
        'publish_velocity: false', 'publish_velocity: true')
    assert changed.count('seed: 7') == 1 and changed.count('publish_velocity: true') == 1
    path = tmp_path / 'plant_sim.yaml'
    path.write_text(changed, encoding='utf-8')
    for namespace in ('', '/bench2', '/site/bench3'):
        got = _namespaced_parameters(path, 'plant_sim', namespace, PlantSimNode)
        assert (got['seed'], got['publish_velocity']) == (7, True), namespace


def test_a_namespaced_node_takes_the_machine_file() -> None:
    got = _namespaced_parameters(REPO / 'config' / 'excavator.yaml', 'any_node', '/bench2')
    assert got['machine.geometry.L1'] == 1.806   # Table 1, boom A-B (m)


def test_every_shipped_parameter_file_is_keyed_for_any_namespace() -> None:
    import yaml
    files = sorted((REPO / 'config').glob('*.yaml'))
    keyed = {}
    for path in files:
        doc = yaml.safe_load(path.read_text(encoding='utf-8'))
        if any(isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
            keyed[path.name] = sorted(doc)
    # A bare `node_name:` key matches that node at the root namespace only.
    assert keyed == {'excavator.yaml': ['/**'],
                     'funnel_controller.yaml': ['/**/funnel_controller'],
                     'plant_sim.yaml': ['/**/plant_sim']}


def test_every_tracked_python_file_has_the_spdx_header() -> None:
    """The whole tree, as `python scripts/spdx_headers.py --check` judges it."""
    run = subprocess.run([sys.executable, str(REPO / 'scripts' / 'spdx_headers.py'), '--check'],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
