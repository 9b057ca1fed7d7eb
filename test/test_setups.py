# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The launch files and the scripts start the same nodes with the same parameters.

launch cannot run here (it is not on the registry), so each launch file is executed against
stand-ins of launch / launch_ros that record what it asks for; a recorded description is then
evaluated for given arguments as launch would (conditions, substitutions) and compared with the
command lines `python -m ua2mdc_ros.ros.setups` starts, which are what the scripts run.
"""

from pathlib import Path
import re
import sys
import types

import pytest
from ua2mdc_ros.ros import setups

ROOT = Path(__file__).resolve().parents[1]
PAIRS = [('lander_demo.launch.py', 'demo.sh'), ('train.launch.py', 'train_ros.sh')]
PARAMS_FILE = '/share/ua2mdc_ros/config/lander.yaml'


class Recorded:
    """A stand-in launch class: remembers its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def stand_in_modules():
    names = {'launch': ['LaunchDescription'],
             'launch.actions': ['DeclareLaunchArgument', 'OpaqueFunction', 'Shutdown'],
             'launch.conditions': ['IfCondition'],
             'launch.substitutions': ['LaunchConfiguration', 'NotEqualsSubstitution'],
             'launch_ros': [], 'launch_ros.actions': ['Node'],
             'launch_ros.parameter_descriptions': ['ParameterValue']}
    modules = {}
    for module_name, classes in names.items():
        module = types.ModuleType(module_name)
        for name in classes:
            setattr(module, name, type(name, (Recorded,), {}))
        modules[module_name] = module
    index = types.ModuleType('ament_index_python.packages')
    index.get_package_share_directory = lambda package: f'/share/{package}'
    modules['ament_index_python.packages'] = index
    return modules


def substitute(value, arguments):
    """Evaluate a recorded substitution as launch would."""
    name = type(value).__name__
    if name == 'LaunchConfiguration':
        return arguments[value.args[0]]
    if name == 'NotEqualsSubstitution':
        left, right = (substitute(v, arguments) for v in value.args)
        return 'true' if left != right else 'false'
    if name == 'ParameterValue':   # a text parameter, passed as it is
        assert value.kwargs == {'value_type': str}
        return substitute(value.args[0], arguments)
    return value


def launched_nodes(launch_file: str, given: dict, monkeypatch):
    """Return (executable, namespace, [params file], {overrides}, ends) per started node."""
    for name, module in stand_in_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    code = (ROOT / 'launch' / launch_file).read_text()
    namespace = {}
    exec(compile(code, launch_file, 'exec'), namespace)
    description = namespace['generate_launch_description']()
    entities = description.args[0]
    arguments = {e.args[0]: e.kwargs['default_value'] for e in entities
                 if type(e).__name__ == 'DeclareLaunchArgument'}
    unknown = set(given) - set(arguments)
    assert not unknown, f'{launch_file} declares no {unknown}'
    arguments.update(given)
    expanded = []
    for e in entities:   # a setup of runs: its nodes come from an OpaqueFunction, as launched
        if type(e).__name__ == 'OpaqueFunction':
            expanded += e.kwargs['function'](types.SimpleNamespace(
                launch_configurations=arguments))
        else:
            expanded.append(e)
    nodes = []
    for e in expanded:
        if type(e).__name__ != 'Node':
            continue
        condition = e.kwargs.get('condition')
        if condition is not None and substitute(condition.args[0], arguments) != 'true':
            continue
        files = [p for p in e.kwargs['parameters'] if isinstance(p, str)]
        overrides = {}
        for p in e.kwargs['parameters']:
            if isinstance(p, dict):
                overrides.update({k: str(substitute(v, arguments)) for k, v in p.items()})
        assert e.kwargs['package'] == 'ua2mdc_ros'
        on_exit = e.kwargs.get('on_exit')
        nodes.append((e.kwargs['executable'],
                      '/' + substitute(e.kwargs['namespace'], arguments).strip('/'), files,
                      overrides, type(on_exit).__name__ == 'Shutdown' or callable(on_exit)))
    return nodes


def script_nodes(setup_name: str, given: dict):
    """Return the same tuples read back from the command lines the setups runner starts."""
    setup = setups.SETUPS[setup_name]
    nodes = []
    for node, line in setups.command_lines(setup, setups.argument_values(
            setup, [f'{k}:={v}' for k, v in given.items()]), Path('/bin'), Path(PARAMS_FILE)):
        assert line[:2] == [f'/bin/{node.executable}', '--ros-args']
        options = line[2:]
        namespace = options[options.index('-r') + 1].removeprefix('__ns:=')
        files = [options[i + 1] for i, o in enumerate(options) if o == '--params-file']
        overrides = dict(options[i + 1].split(':=', 1) for i, o in enumerate(options)
                         if o == '-p')
        # "" is an empty string, '...' a text parameter (setups.TEXT_PARAMETERS)
        overrides = {k: '' if v == '""' else v[1:-1].replace("''", "'")
                     if k in setups.TEXT_PARAMETERS else v for k, v in overrides.items()}
        nodes.append((node.executable, namespace, files, overrides, node.ends_setup))
    return nodes


def script_invocation(script: str):
    """Return (setup name, {argument: the script's default}) of the script's setups call."""
    text = (ROOT / 'scripts' / script).read_text()
    call = re.search(r'python -m ua2mdc_ros\.ros\.setups (\w+)(.*)', text)
    assert call, f'{script} does not run ua2mdc_ros.ros.setups'
    defaults = {}
    for name, value in re.findall(r'(\w+):="([^"]*)"', call.group(2)):
        variable = re.fullmatch(r'\$\{?(\w+)(?::-([^}]*))?\}?', value)
        default = variable.group(2)
        if default is None:     # VAR=${VAR:-default} earlier in the script
            earlier = re.search(rf'^{variable.group(1)}=\$\{{{variable.group(1)}:-([^}}]*)\}}',
                                text, re.M)
            default = earlier.group(1) if earlier else ''
        defaults[name] = default
    return call.group(1), defaults


@pytest.mark.parametrize('launch_file,script', PAIRS)
def test_a_launch_file_starts_what_its_script_starts(launch_file, script, monkeypatch):
    setup_name, script_defaults = script_invocation(script)
    setup = setups.SETUPS[setup_name]
    assert setup_name in (ROOT / 'launch' / launch_file).read_text()
    # the script's own defaults are the setup's (no second default that could drift)
    assert script_defaults == {a.name: a.default for a in setup.arguments
                               if a.name in script_defaults}
    assert launched_nodes(launch_file, {}, monkeypatch) == script_nodes(setup_name, {})
    # every argument changed at once, the optional nodes included
    changed = {a.name: (a.default + '7' if a.default else 'flight.mcap')
               for a in setup.arguments}
    launched = launched_nodes(launch_file, changed, monkeypatch)
    assert launched == script_nodes(setup_name, changed)
    assert len(launched) == len(setup.nodes)


def test_training_setups_pace_the_vehicle_and_stop_with_the_monitor(monkeypatch):
    """The trainer paces the lander (lander.yaml's max_unlearned reaches sim_bridge)."""
    nodes = {n[0]: n for n in launched_nodes('train.launch.py', {}, monkeypatch)}
    assert set(nodes) == {'trainer_node', 'policy_node', 'monitor', 'sim_bridge'}
    assert nodes['sim_bridge'][2] == [PARAMS_FILE]
    assert 'max_unlearned: 4' in (ROOT / 'config' / 'lander.yaml').read_text()
    assert nodes['policy_node'][3] == {'mode': 'explore', 'checkpoint': 'none',
                                       'follow_trainer': 'True', 'seed': '0',
                                       'weights_topic': '/ua2mdc/weights'}
    assert [n[0] for n in nodes.values() if n[4]] == ['monitor']


def test_many_seeds_start_independent_runs_as_launch_and_the_script_do(monkeypatch):
    """seeds:=3,4 -> two runs, each its own namespace, weights topic and checkpoint folder."""
    given = {'seeds': '3,4', 'checkpoint_dir': 'runs', 'config': '{"cvar_alpha": 0.1}',
             'precision': 'fp32'}
    launched = launched_nodes('train.launch.py', given, monkeypatch)
    assert launched == script_nodes('train', given)
    assert len(launched) == 2 * len(setups.SETUPS['train'].nodes)
    for seed in (3, 4):
        run = {n[0]: n for n in launched if n[1] == f'/lander_seed{seed}'}
        assert set(run) == {'trainer_node', 'policy_node', 'monitor', 'sim_bridge'}
        trainer, policy = run['trainer_node'][3], run['policy_node'][3]
        assert trainer['vehicle_namespaces'] == f"['/lander_seed{seed}']"
        assert trainer['weights_topic'] == policy['weights_topic'] == \
            f'/ua2mdc/lander_seed{seed}/weights'
        assert trainer['checkpoint_dir'] == f'runs/seed{seed}'
        assert trainer['config'] == '{"cvar_alpha": 0.1}' and trainer['precision'] == 'fp32'
        assert trainer['seed'] == policy['seed'] == run['sim_bridge'][3]['seed'] == str(seed)
        assert run['monitor'][4]    # the setup ends once both monitors have
    with pytest.raises(ValueError, match='repeats'):
        setups.train_runs({'seeds': '3,3', 'namespace': 'lander', 'checkpoint_dir': 'x'})
    train = setups.SETUPS['train']
    with pytest.raises(ValueError, match='integers'):
        setups.command_lines(train, setups.argument_values(train, ['seeds:=3,x']), Path('/bin'),
                             Path(PARAMS_FILE))


def test_a_resumed_run_flies_new_episodes_with_new_noise(monkeypatch, tmp_path):
    """Its vehicle and policy get a seed of their own per start; the trainer keeps its seed."""
    given = {'seeds': '3,4', 'checkpoint_dir': str(tmp_path), 'namespace': 'lander'}
    fresh = {run['seed']: run for run in setups.train_runs(given)}
    assert fresh[3]['stream_seed'] == 3 and fresh[4]['stream_seed'] == 4
    (tmp_path / 'seed3').mkdir()
    (tmp_path / 'seed3' / 'progress.json').write_text(
        '{"run": 1, "updates": 900, "transitions": 1000, "clean": true}')
    first = {run['seed']: run['stream_seed'] for run in setups.train_runs(given)}
    assert first[4] == 4 and first[3] != 3                     # seed 3 resumes, 4 is fresh
    assert setups.train_runs(given)[0]['stream_seed'] == first[3]   # the same start: the same
    (tmp_path / 'seed3' / 'progress.json').write_text(
        '{"run": 1, "updates": 1900, "transitions": 2000, "clean": true}')
    again = setups.train_runs(given)[0]['stream_seed']
    assert len({3, first[3], again}) == 3      # each start its own: no episode stream twice
    launched = launched_nodes('train.launch.py', given, monkeypatch)
    assert launched == script_nodes('train', given)
    run = {n[0]: n[3] for n in launched if n[1] == '/lander_seed3'}
    assert run['trainer_node']['seed'] == '3'
    assert run['policy_node']['seed'] == run['sim_bridge']['seed'] == str(again)


def test_an_unknown_argument_is_one_line_naming_the_choices(capsys):
    assert setups.main(['demo', 'episode:=3', '--print']) == 2
    err = capsys.readouterr().err.strip()
    assert '\n' not in err and "'episode:=3'" in err and 'episodes:=...' in err


def test_the_ros_evidence_script_refuses_a_precision_it_has_no_folder_for(tmp_path):
    """train_ros_validated.sh SEED fp16: one line and exit 2, before it sets anything up."""
    import shutil
    import subprocess
    if shutil.which('bash') is None:
        pytest.skip('bash is not installed')
    done = subprocess.run(['bash', str(ROOT / 'scripts' / 'train_ros_validated.sh'), '3', 'fp16'],
                          capture_output=True, text=True, cwd=tmp_path,
                          env={'PATH': '/usr/bin:/bin', 'XDG_CACHE_HOME': str(tmp_path)})
    assert done.returncode == 2
    assert done.stderr == ('train_ros_validated.sh: PRECISION must be fp32 or bf16, got fp16\n')
    assert list(tmp_path.iterdir()) == []   # no state folder in the cache
    assert not list((ROOT / 'results' / 'ros_validated').glob('*fp16*'))   # nor a results one
