"""Lint tests as ament_python packages have them: flake8, pep257 (pydocstyle), ROS-free cores."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('pam_sim', 'pam_control', 'pam_identify')
LINTED = (*PACKAGES, 'test', 'bench', 'setup.py')
MAX_LINE_LENGTH = 99

#: ament_pep257's default convention "ament": every pydocstyle code except these.
AMENT_PEP257_IGNORE = frozenset({'D100', 'D101', 'D102', 'D103', 'D104', 'D105', 'D106', 'D107',
                                 'D203', 'D212', 'D404'})

#: The ROS-free cores (DESIGN "functional core, thin shell"): numpy/scipy only, no rclpy.
CORE_MODULES = (
    'pam_sim.plant', 'pam_sim.arx_plant', 'pam_sim.disturbances', 'pam_sim.parameters',
    'pam_identify.arx', 'pam_identify.model_file', 'pam_identify.least_squares',
    'pam_identify.ga', 'pam_identify.mga', 'pam_identify.encoding', 'pam_identify.objective',
    'pam_identify.identification', 'pam_identify.bag_io', 'pam_identify.report',
    'pam_identify.empirical', 'pam_identify.validation', 'pam_identify.structure',
    'pam_control.mrls', 'pam_control.laws', 'pam_control.mvc', 'pam_control.gpc',
    'pam_control.pid', 'pam_control.trajectory', 'pam_control.metrics', 'pam_control.scenario',
    'pam_control.carima', 'pam_control.law_common', 'pam_control.polynomials',
)

#: Top-level modules that mean "this imported ROS": rclpy and the ROS message packages.
ROS_MODULE_PREFIXES = ('rclpy', 'rcl_interfaces', 'builtin_interfaces', 'rosidl_')


def python_files() -> list[Path]:
    """Every Python file under the linted paths, sorted."""
    files: list[Path] = []
    for name in LINTED:
        path = REPO_ROOT / name
        files.extend(sorted(path.rglob('*.py')) if path.is_dir() else [path])
    return [f for f in files if '__pycache__' not in f.parts]


def _existing(modules: tuple[str, ...]) -> list[str]:
    return [m for m in modules if (REPO_ROOT / (m.replace('.', '/') + '.py')).exists()]


@pytest.mark.linter
def test_flake8():
    pytest.importorskip('flake8')
    result = subprocess.run(
        [sys.executable, '-m', 'flake8', f'--max-line-length={MAX_LINE_LENGTH}', *LINTED],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode in (0, 1), result.stderr
    violations = result.stdout.strip()
    assert not violations, f'flake8 (max-line-length {MAX_LINE_LENGTH}):\n{violations}'


@pytest.mark.linter
def test_pep257():
    pydocstyle = pytest.importorskip('pydocstyle')
    from pydocstyle.violations import Error, ErrorRegistry

    select = sorted(set(ErrorRegistry.get_error_codes()) - AMENT_PEP257_IGNORE)
    found = []
    for problem in pydocstyle.check([str(f) for f in python_files()], select=select):
        if isinstance(problem, Error):
            where = Path(problem.filename).relative_to(REPO_ROOT)
            found.append(f'{where}:{problem.line}: {problem.code} {problem.short_desc}')
        else:
            found.append(str(problem))
    assert not found, f'{len(found)} pep257 (ament convention) problems:\n' + '\n'.join(found)


def _missing_docstrings(path: Path, root: Path = REPO_ROOT) -> list[str]:
    """Public module, classes, functions and methods of ``path`` without a docstring."""
    tree = ast.parse(path.read_text(), filename=str(path))
    where = path.relative_to(root)
    missing = [] if ast.get_docstring(tree) else [f'{where}:1: module']

    def visit(body: list[ast.stmt], scope: str) -> None:
        for node in body:
            if not isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            if node.name.startswith('_'):
                continue        # private, and dunder methods (D105/D107 are not asked for)
            if ast.get_docstring(node) is None:
                kind = 'class' if isinstance(node, ast.ClassDef) else 'function'
                missing.append(f'{where}:{node.lineno}: {kind} {scope}{node.name}')
            if isinstance(node, ast.ClassDef):
                visit(node.body, f'{scope}{node.name}.')

    visit(tree.body, '')
    return missing


@pytest.mark.linter
def test_public_definitions_have_docstrings():
    missing = [item for package in PACKAGES
               for path in sorted((REPO_ROOT / package).glob('*.py'))
               for item in _missing_docstrings(path)]
    assert not missing, f'{len(missing)} public definitions without a docstring:\n' + \
        '\n'.join(missing)


@pytest.mark.linter
def test_missing_docstring_finder_sees_what_it_should(tmp_path):
    # The checker itself: a public function and a public method without docstrings are
    # found, private ones and documented ones are not.
    source = tmp_path / 'sample.py'
    source.write_text('"""Module."""\n\n\ndef documented():\n    """Yes."""\n\n\n'
                      'def bare():\n    pass\n\n\ndef _private():\n    pass\n\n\n'
                      'class Thing:\n    """A thing."""\n\n    def method(self):\n        pass\n\n'
                      '    def __repr__(self):\n        return ""\n')
    found = _missing_docstrings(source, tmp_path)
    assert found == ['sample.py:8: function bare', 'sample.py:19: function Thing.method']


@pytest.mark.linter
def test_core_module_list_exists():
    # A renamed or removed core must be noticed here, not silently skipped below.
    assert _existing(CORE_MODULES) == list(CORE_MODULES)


_PROBE = (
    'import importlib, sys\n'
    'modules, prefixes = sys.argv[1].split(","), tuple(sys.argv[2:])\n'
    'for module in modules:\n'
    '    importlib.import_module(module)\n'
    'print(" ".join(sorted({n.split(".")[0] for n in sys.modules '
    'if n.split(".")[0].startswith(prefixes) or n.split(".")[0].endswith("_msgs")})))\n'
)


def _ros_modules_after_importing(modules: list[str]) -> str:
    """List the ROS top modules in ``sys.modules`` of a fresh interpreter after ``modules``."""
    result = subprocess.run([sys.executable, '-c', _PROBE, ','.join(modules),
                             *ROS_MODULE_PREFIXES],
                            cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f'import {modules} failed:\n{result.stderr}'
    return result.stdout.strip()


@pytest.mark.linter
def test_ros_free_cores_do_not_import_rclpy():
    # All cores in one fresh interpreter: whatever they pull in, directly or through a package
    # __init__, must leave rclpy and every ROS message package out of sys.modules. Only when
    # that fails is each core probed alone, to name the offenders.
    cores = _existing(CORE_MODULES)
    together = _ros_modules_after_importing(cores)
    if not together:
        return
    offenders = {module: found for module in cores
                 if (found := _ros_modules_after_importing([module]))}
    pytest.fail(f'ROS modules imported by the ROS-free cores: {offenders or together}')


@pytest.mark.linter
def test_ros_probe_notices_rclpy():
    # The probe itself: a ROS shell module is reported (so an empty answer above means
    # something).
    assert 'rclpy' in _ros_modules_after_importing(['pam_sim.plant', 'pam_sim.ros_common'])
