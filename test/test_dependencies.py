"""
Every package the installed code imports is declared, in package.xml and in requirements.txt.

The imports are read with ``ast`` from every file under ``rms_rate_governor/``, function-local
ones included. In package.xml a non-ROS package is declared by its rosdep key (``ROSDEP_KEYS``)
and a ROS package by its own name; the packages rosdep has no key for (``PIP_ONLY``) are on the
``pip install`` line of docs/testing.md and in package.xml's comment instead. In requirements.txt
the distribution that installs the module must be listed, or be a ROS package that a listed
``ros-jazzy-*`` distribution pulls in. A module imported by a name built at run time (the bag's
message types in ``bags/replay.py``) is not seen.
"""

import ast
from importlib import metadata
import os
import re
import sys
import xml.etree.ElementTree as ET

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = 'rms_rate_governor'
PACKAGE_XML = os.path.join(REPO, 'package.xml')
TESTING_MD = os.path.join(REPO, 'docs', 'testing.md')
COLCON_SECTION = '## The colcon route (a full ROS 2 Jazzy install)'

# import name -> the package.xml names accepted for it: rosdep keys, from rosdistro's
# rosdep/python.yaml. An import not listed is a ROS package, declared by its own name.
ROSDEP_KEYS = {
    'numpy': ('python3-numpy',),
    'numba': ('python3-numba',),
    'yaml': ('python3-yaml',),
    'matplotlib': ('python3-matplotlib',),
    'tqdm': ('python3-tqdm',),
    'mujoco': ('python3-mujoco-pip',),
    'rosbags': ('python3-rosbags-pip',),
}
# import name -> distribution, for the packages with no rosdep key: the pip install line of
# docs/testing.md installs them and package.xml's comment names them
PIP_ONLY = {'dask': 'dask', 'distributed': 'distributed'}
# a module that needs a package other than its top level: dask.distributed is dask's front to
# the distributed package (dask's extra "distributed")
ALSO_NEEDS = {'dask.distributed': 'distributed'}
# exec_depends that the package's modules do not import -> the installed files that do: the
# launch files (share/rms_rate_governor/launch), which ros2 launch runs
NOT_IMPORTED = {'launch': 'launch', 'launch_ros': 'launch'}


def needed(name):
    """Return the packages that importing the dotted module ``name`` needs."""
    packages = {name.split('.')[0]}
    for module, package in ALSO_NEEDS.items():
        if name == module or name.startswith(module + '.'):
            packages.add(package)
    return packages


def imports_of(root, package=PACKAGE):
    """
    Return ``{package: [files]}``: what the .py files under ``root`` import.

    Absolute imports at any depth, by their top-level package (and ``ALSO_NEEDS``); relative
    imports, ``package`` itself and the standard library are left out. The files are given
    relative to the parent of ``root``.
    """
    base = os.path.dirname(os.path.abspath(root))
    found = {}
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != '__pycache__')
        for name in sorted(f for f in files if f.endswith('.py')):
            path = os.path.join(folder, name)
            with open(path, encoding='utf-8') as stream:
                tree = ast.parse(stream.read(), path)
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    dotted = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    dotted = [node.module] + [f'{node.module}.{a.name}' for a in node.names]
                else:
                    continue
                for module in set().union(*map(needed, dotted)):
                    if module != package and module not in sys.stdlib_module_names:
                        found.setdefault(module, set()).add(os.path.relpath(path, base))
    return {module: sorted(files) for module, files in sorted(found.items())}


def exec_depends(path=PACKAGE_XML):
    """Return the names of package.xml's ``exec_depend`` and ``depend`` elements, in order."""
    root = ET.parse(path).getroot()
    return [e.text.strip() for e in root if e.tag in ('exec_depend', 'depend')]


def xml_comments(path=PACKAGE_XML):
    """Return the text of package.xml's comments."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(path, parser=parser).getroot()
    return '\n'.join(e.text for e in root.iter() if e.tag is ET.Comment)


def pip_line(path=TESTING_MD):
    """Return ``{distribution: version}`` of the ``pip install`` line of the colcon route."""
    with open(path, encoding='utf-8') as stream:
        text = stream.read()
    assert COLCON_SECTION in text, f'{path} has no section "{COLCON_SECTION}"'
    section = text.split(COLCON_SECTION, 1)[1].split('\n## ', 1)[0]
    lines = [line for line in section.splitlines() if line.startswith('pip install ')]
    assert len(lines) == 1, f'{path}: {len(lines)} "pip install" lines in "{COLCON_SECTION}"'
    pins = {}
    for word in lines[0].split()[2:]:
        if not word.startswith('-'):
            name, _, version = word.partition('==')
            assert version, f'{path}: {word} on the pip install line has no ==version'
            pins[canonicalize_name(name)] = version
    return pins


def requirements(path):
    """Return the requirements of a requirements or constraints file."""
    with open(path, encoding='utf-8') as stream:
        lines = [line.split('#', 1)[0].strip() for line in stream]
    return [Requirement(line) for line in lines if line]


def package_xml_problems(imports, depends, pip_installed):
    """Return a message for each import that package.xml (or the pip install line) lacks."""
    problems = []
    for module, files in imports.items():
        if module in PIP_ONLY:
            declared = canonicalize_name(PIP_ONLY[module]) in pip_installed
            where = f'the pip install line of docs/testing.md (as {PIP_ONLY[module]})'
        else:
            accepted = ROSDEP_KEYS.get(module, (module,))
            declared = any(name in depends for name in accepted)
            where = f'package.xml (as the exec_depend {" or ".join(accepted)})'
        if not declared:
            problems.append(f'{module}, imported by {", ".join(files)}, is not declared in '
                            f'{where}')
    return problems


def unused_depends(imports, depends):
    """Return the exec_depends that no import needs and ``NOT_IMPORTED`` does not list."""
    used = set(NOT_IMPORTED)
    for module in imports:
        used.update(ROSDEP_KEYS.get(module, (module,)))
    return [name for name in depends if name not in used]


def dependencies(distribution, extra=''):
    """Return the distributions ``distribution`` requires; with ``extra``, those it adds."""
    names = set()
    for line in metadata.requires(distribution) or ():
        req = Requirement(line)
        if extra:
            wanted = req.marker is not None and req.marker.evaluate({'extra': extra}) and \
                not req.marker.evaluate({'extra': ''})
        else:
            wanted = req.marker is None or req.marker.evaluate({'extra': ''})
        if wanted:
            names.add(canonicalize_name(req.name))
    return names


def declared_distributions(listed):
    """
    Return the normalised names of the distributions the requirements ``listed`` declare.

    Each one listed, those its listed extras add (``dask[distributed]``), and the ``ros-*``
    distributions a listed ``ros-jazzy-*`` one pulls in (the ROS wheels' entry points:
    ``ros-jazzy-common-interfaces`` brings ``ros-geometry-msgs``, among others).
    """
    declared = set()
    for req in listed:
        name = canonicalize_name(req.name)
        declared.add(name)
        for extra in req.extras:
            declared |= dependencies(req.name, extra)
        if name.startswith('ros-jazzy-'):
            seen, todo = set(), [name]
            while todo:
                for sub in dependencies(todo.pop()):
                    if sub.startswith('ros-') and sub not in seen:
                        seen.add(sub)
                        todo.append(sub)
            declared |= seen
    return declared


def distributions_of(module, index):
    """Return the normalised names of the distributions that install the package ``module``."""
    if module in index:
        return {canonicalize_name(name) for name in index[module]}
    # a package below a directory that a .pth file puts on sys.path, which
    # packages_distributions() reports by that directory: pin installs pinocchio under
    # cmeel.prefix/lib/pythonX.Y/site-packages
    return {canonicalize_name(dist.metadata['Name']) for dist in metadata.distributions()
            if any(f.parts[-3:] == ('site-packages', module, '__init__.py') or
                   f.parts[-2:] == ('site-packages', module + '.py') for f in dist.files or ())}


def requirement_problems(imports, declared, index):
    """Return a message for each import whose distribution the requirements do not declare."""
    problems = []
    for module, files in imports.items():
        found = distributions_of(module, index)
        if not found:
            problems.append(f'{module}, imported by {", ".join(files)}, is installed by no '
                            f'distribution here; requirements.txt does not declare it')
        elif not found & declared:
            problems.append(f'{module}, imported by {", ".join(files)}, comes from '
                            f'{" or ".join(sorted(found))}, which requirements.txt does not list')
    return problems


@pytest.fixture(scope='module')
def imports():
    """Return what the package imports."""
    return imports_of(os.path.join(REPO, PACKAGE))


@pytest.fixture(scope='module')
def pip_installed():
    """Return ``(declared, index)``; skip unless the ROS packages come from pip here."""
    try:
        metadata.distribution('ros-jazzy-rclpy')
    except metadata.PackageNotFoundError:
        pytest.skip('the ROS packages do not come from pip here; requirements.txt is the pip '
                    'route')
    declared = declared_distributions(requirements(os.path.join(REPO, 'requirements.txt')))
    return declared, metadata.packages_distributions()


def test_package_xml_declares_every_import(imports):
    # the scan sees module-level and function-local imports, and dask.distributed's package
    assert {'rclpy', 'numpy', 'mujoco', 'tqdm', 'dask', 'distributed'} <= set(imports), imports
    problems = package_xml_problems(imports, exec_depends(), pip_line())
    assert not problems, '\n'.join(problems)


def test_every_exec_depend_is_used(imports):
    unused = unused_depends(imports, exec_depends())
    assert not unused, f'exec_depends nothing imports: {", ".join(unused)}'
    for name, folder in NOT_IMPORTED.items():
        assert name in imports_of(os.path.join(REPO, folder)), f'{folder}/ does not import {name}'


def test_the_pip_line_is_the_pip_only_packages_at_the_tested_versions():
    pins = pip_line()
    assert set(pins) == {canonicalize_name(d) for d in PIP_ONLY.values()}, pins
    tested = {canonicalize_name(r.name): r.specifier
              for r in requirements(os.path.join(REPO, 'constraints.txt'))}
    for name, version in pins.items():
        assert tested.get(name) == f'=={version}', \
            f'docs/testing.md pins {name}=={version}; constraints.txt: {tested.get(name)}'
    comments = xml_comments()
    for distribution in PIP_ONLY.values():
        assert re.search(rf'\b{re.escape(distribution)}\b', comments), \
            f"package.xml's comments do not name {distribution}, which comes from pip"


def test_requirements_declare_every_import(imports, pip_installed):
    problems = requirement_problems(imports, *pip_installed)
    assert not problems, '\n'.join(problems)


@pytest.fixture
def tree(tmp_path):
    """Write a small package, ``demo``, with declared, undeclared and ignored imports."""
    (tmp_path / 'demo' / 'sub').mkdir(parents=True)
    (tmp_path / 'demo' / '__init__.py').write_text(
        'import os\nfrom . import sub\nimport demo.sub\nimport numpy as np\n', encoding='utf-8')
    (tmp_path / 'demo' / 'sub' / '__init__.py').write_text('', encoding='utf-8')
    (tmp_path / 'demo' / 'sub' / 'run.py').write_text(
        'def run():\n    from undeclared_pkg.part import thing\n'
        '    from dask.distributed import Client\n    import packaging\n'
        '    return thing, Client, packaging\n', encoding='utf-8')
    return tmp_path / 'demo'


def test_an_undeclared_import_is_reported(tree):
    imports = imports_of(str(tree), package='demo')
    run = os.path.join('demo', 'sub', 'run.py')
    assert imports == {'dask': [run], 'distributed': [run], 'numpy': [os.path.join('demo',
                       '__init__.py')], 'packaging': [run], 'undeclared_pkg': [run]}
    problems = package_xml_problems(imports, exec_depends(), {'dask'})
    assert problems == [
        f'distributed, imported by {run}, is not declared in the pip install line of '
        'docs/testing.md (as distributed)',
        f'packaging, imported by {run}, is not declared in package.xml (as the exec_depend '
        'packaging)',
        f'undeclared_pkg, imported by {run}, is not declared in package.xml (as the exec_depend '
        'undeclared_pkg)']
    assert 'rclpy' in unused_depends(imports, exec_depends())


def test_an_undeclared_distribution_is_reported(tree, pip_installed):
    run = os.path.join('demo', 'sub', 'run.py')
    problems = requirement_problems(imports_of(str(tree), package='demo'), *pip_installed)
    # packaging is installed (pytest needs it) but not listed
    assert problems == [
        f'packaging, imported by {run}, comes from packaging, which requirements.txt does not '
        'list',
        f'undeclared_pkg, imported by {run}, is installed by no distribution here; '
        'requirements.txt does not declare it']
