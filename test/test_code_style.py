# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Linters as ROS 2 Python packages run them (ament_flake8, ament_pep257), and our own."""

import ast
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest

ROOT = Path(__file__).resolve().parents[1]


# what the linters check: every Python file of the package (build/, install/ and .venv/ are
# not the package's and hold files ament's defaults would otherwise walk into)
LINTED = ['policies', 'sim_bridge', 'ua2mdc_ros', 'test', 'bench', 'launch', 'scripts',
          'examples', 'setup.py']


@pytest.mark.linter
def test_flake8():
    """Run ament_flake8 with its Jazzy configuration, as a ROS package's test_flake8.py does."""
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=[str(ROOT / path) for path in LINTED])
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)


@pytest.mark.linter
def test_pep257():
    """Run ament_pep257 with its Jazzy ('ament') convention, as a ROS package's test does."""
    from ament_pep257.main import main
    assert main(argv=[str(ROOT / path) for path in LINTED]) == 0, 'docstring style errors'


def test_package_xml_is_format_3_ament_python():
    root = ElementTree.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.find('name').text == 'ua2mdc_ros'
    assert root.find('export/build_type').text == 'ament_python'
    depends = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'std_msgs', 'diagnostic_msgs', 'nav_msgs'} <= depends


def test_policies_never_import_rclpy():
    """The learning core must import on a machine without ROS."""
    code = ('import sys, policies, policies.files.checkpoint, sim_bridge, sim_bridge.bridge; '
            'assert "rclpy" not in sys.modules, "rclpy was imported"')
    result = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr


def package_imports() -> dict:
    """Return {module: the package's modules it imports}, imports inside functions included."""
    modules = {}
    for package in ('policies', 'sim_bridge', 'ua2mdc_ros'):
        for path in (ROOT / package).rglob('*.py'):
            parts = path.relative_to(ROOT).with_suffix('').parts
            modules['.'.join(parts[:-1] if path.stem == '__init__' else parts)] = path
    graph = {}
    for name, path in modules.items():
        imported = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                imported.add(node.module)   # `from package import module` names a module too
                imported.update(f'{node.module}.{alias.name}' for alias in node.names)
        graph[name] = (imported & set(modules)) - {name}
    return graph


def test_no_module_imports_one_that_imports_it_back():
    """No import circle, direct or through others, even through a lazy import in a function."""
    graph = package_imports()
    # the walk sees imports
    assert graph['ua2mdc_ros.runtime.policy_runtime'] >= {'policies.registry'}

    def reaches(start, goal, seen):
        return any(nxt == goal or (nxt not in seen and not seen.add(nxt) and
                                   reaches(nxt, goal, seen)) for nxt in graph[start])
    circles = sorted(name for name in graph if reaches(name, name, set()))
    assert not circles, f'modules on an import circle: {circles}'


# ua2mdc_ros/ by role, top down: each imports only the roles below it (docs/ARCHITECTURE.md)
ROLES = ('tools', 'nodes', 'runtime', 'logs', 'ros', 'wire')


def test_each_role_of_ua2mdc_ros_imports_only_the_roles_below_it():
    graph = package_imports()
    assert set(ROLES) == {p.name for p in (ROOT / 'ua2mdc_ros').iterdir() if p.is_dir()
                          and (p / '__init__.py').exists()}, 'a role folder not in ROLES'
    upward = []
    for module, imported in graph.items():
        parts = module.split('.')
        if parts[0] != 'ua2mdc_ros' or len(parts) < 3:
            continue
        for other in imported:
            other_parts = other.split('.')
            if other_parts[0] == 'ua2mdc_ros' and len(other_parts) >= 2 and \
                    other_parts[1] in ROLES and \
                    ROLES.index(other_parts[1]) < ROLES.index(parts[1]):
                upward.append(f'{module} -> {other}')
    assert graph['ua2mdc_ros.nodes.policy_node'] >= {'ua2mdc_ros.runtime.policy_runtime'}
    assert not upward, upward
    # and docs/ARCHITECTURE.md lists the roles in this order, every module under its role
    note = (ROOT / 'docs' / 'ARCHITECTURE.md').read_text()
    places = [note.index(f'  - `{role}/`') for role in ROLES]
    assert places == sorted(places)
    for role in ROLES:
        section = note[note.index(f'  - `{role}/`'):]
        section = section[:section.index('\n  - `', 1)] if '\n  - `' in section[1:] else section
        for module in (ROOT / 'ua2mdc_ros' / role).glob('*.py'):
            if module.stem != '__init__':
                assert module.stem in section, f'{role}/{module.name} not in its role'


def test_every_source_file_carries_the_license_of_package_xml():
    """
    A copyright / license check of our own (ament_copyright is not on the registry).

    Each Python and shell file names its license by SPDX identifier in its first lines, and it is
    the one package.xml declares and LICENSE holds.
    """
    declared = ElementTree.parse(ROOT / 'package.xml').getroot().find('license').text
    assert declared == 'Apache-2.0'
    assert 'Apache License' in (ROOT / 'LICENSE').read_text()[:200]
    folders = ('policies', 'sim_bridge', 'ua2mdc_ros', 'test', 'bench', 'scripts', 'launch',
               'examples')
    files = [p for folder in folders for p in (ROOT / folder).rglob('*')
             if p.suffix in ('.py', '.sh') and p.is_file()] + [ROOT / 'setup.py']
    missing = [str(p.relative_to(ROOT)) for p in files
               if f'SPDX-License-Identifier: {declared}' not in
               '\n'.join(p.read_text().splitlines()[:4])]
    assert len(files) > 50 and not missing, missing


def test_the_architecture_note_names_only_what_exists():
    """
    Docs/ARCHITECTURE.md says where each equation lives.

    Each `file.py`: `name` it names must be there, so the note cannot drift from the code
    unnoticed.
    """
    import re
    text = (ROOT / 'docs' / 'ARCHITECTURE.md').read_text()
    pairs = re.findall(r'`([\w/]+\.py)`: ((?:`[\w.]+`(?:, )?)+)', text)
    assert len(pairs) >= 8
    for path, names in pairs:
        source = (ROOT / path).read_text()
        for name in re.findall(r'`([\w.]+)`', names):
            assert re.search(rf'(def|class) {name.split(".")[-1]}\b|^{name} = ', source,
                             re.MULTILINE), (path, name)


# a house a newcomer can read: rooms of about a dozen modules, modules of about 400 lines
MAX_MODULES_PER_FOLDER = 13
MAX_MODULE_LINES = 410


def test_no_folder_of_the_product_is_crowded_and_no_module_is_long():
    folders = [p for package in ('policies', 'sim_bridge', 'ua2mdc_ros')
               for p in [ROOT / package, *(ROOT / package).rglob('*')]
               if p.is_dir() and (p / '__init__.py').exists()]
    crowded = {str(f.relative_to(ROOT)): n for f in folders
               if (n := len([m for m in f.glob('*.py') if m.stem != '__init__'])) >
               MAX_MODULES_PER_FOLDER}
    assert not crowded, f'folders of over {MAX_MODULES_PER_FOLDER} modules: {crowded}'
    long = {str(m.relative_to(ROOT)): n for f in folders for m in f.glob('*.py')
            if (n := len(m.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f'modules of over {MAX_MODULE_LINES} lines: {long}'
