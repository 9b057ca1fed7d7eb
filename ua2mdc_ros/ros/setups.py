# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
The package's two ready-made setups, described once: the demo flight and training through ROS.

A setup is its arguments and its nodes (executable, namespace, parameters on top of
config/lander.yaml). launch/lander_demo.launch.py and launch/train.launch.py build their launch
descriptions from it, and `python -m ua2mdc_ros.ros.setups` starts the same nodes as separate
processes for installs without `ros2 launch` (scripts/demo.sh and scripts/train_ros.sh run it),
so a launch file and its script cannot start different nodes or parameters.

    python -m ua2mdc_ros.ros.setups demo episodes:=5 mode:=realtime record:=flight.mcap
    python -m ua2mdc_ros.ros.setups train episodes:=600
    python -m ua2mdc_ros.ros.setups train seeds:=3,4 config:='{"cvar_alpha": 0.1}'
    python -m ua2mdc_ros.ros.setups demo --print      # the command lines only

A setup ends when its monitors have seen `episodes` landings (or their vehicles stopped); the
other nodes then get SIGINT, as Ctrl-C gives every node. The train setup starts one run per seed
of `seeds`: its own trainer, policy, vehicle and monitor (`train_runs` names their namespace,
weights topic and checkpoint folder), independent of the others on the same ROS domain.
"""

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import signal
import subprocess
import sys
from typing import Callable, Dict, List, Optional, Tuple, Union

PACKAGE = 'ua2mdc_ros'


@dataclass(frozen=True)
class Argument:
    """A value the user may set when starting a setup (`name:=value`)."""

    name: str
    default: str
    description: str


@dataclass(frozen=True)
class FromArgument:
    """A parameter or namespace whose value is the argument `name`'s."""

    name: str


Value = Union[str, int, float, list, FromArgument]


@dataclass(frozen=True)
class NodeLaunch:
    """One node of a setup: what to start, where, with what on top of config/lander.yaml."""

    executable: str
    namespace: Value = 'lander'
    parameters: Tuple[Tuple[str, Value], ...] = ()
    params_file: bool = True          # config/lander.yaml first, then `parameters`
    only_if: Optional[str] = None     # started only when this argument is not empty
    ends_setup: bool = False          # when it exits, the setup stops the other nodes


@dataclass(frozen=True)
class Setup:
    description: str
    arguments: Tuple[Argument, ...]
    nodes: Tuple[NodeLaunch, ...]
    # the nodes are started once per run: each run's own values (FromArgument names) from the
    # arguments (None: one run, the arguments alone)
    runs: Optional[Callable[[Dict[str, str]], List[Dict[str, object]]]] = None


def stream_seed(seed: int, checkpoint_dir: str) -> int:
    """
    Return the seed of a run's vehicle and policy: `seed`, or one of its own for a resumed run.

    The trainer resumes its random state from resume.pt; the vehicle and the policy start
    theirs afresh, and with `seed` a resumed run would fly its first episodes again, with the
    same exploration noise. A resumed run's seed follows from the transitions it has learned
    (its progress.json), which grow at each start: it flies new episodes, as an unbroken run.
    """
    if checkpoint_dir in ('', 'none'):
        return seed
    try:
        progress = json.loads((Path(checkpoint_dir) / 'progress.json').read_text())
        transitions = int(progress['transitions'])
    except (OSError, ValueError, KeyError, TypeError):
        return seed                  # a fresh run (or no readable progress): the seed asked
    return seed if transitions <= 0 else (seed * 1_000_003 + transitions) % 2**31


def train_runs(arguments: Dict[str, str]) -> List[Dict[str, object]]:
    """
    Return each training run's values: one run per seed of `seeds`.

    A run's namespace is `namespace` (one seed) or `<namespace>_seed<seed>` (several); its
    trainer's weights go to /ua2mdc/weights for the run in /lander, else to
    /ua2mdc/<namespace>/weights, so that no policy hears another run's trainer; its checkpoint
    folder is `checkpoint_dir` (one seed) or `checkpoint_dir/seed<seed>`; its vehicle and
    policy are seeded by stream_seed.
    """
    try:
        seeds = [int(seed) for seed in arguments['seeds'].split(',')]
    except ValueError:
        raise ValueError('seeds must be integers separated by commas, got '
                         f"{arguments['seeds']!r}") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds repeats a seed: {arguments['seeds']!r}")
    base, folder = arguments['namespace'].strip('/'), arguments['checkpoint_dir']
    runs = []
    for seed in seeds:
        namespace = base if len(seeds) == 1 else f'{base}_seed{seed}'
        run_folder = folder if len(seeds) == 1 or folder in ('', 'none') else \
            str(Path(folder) / f'seed{seed}')
        runs.append({
            'seed': seed, 'stream_seed': stream_seed(seed, run_folder),
            'run_namespace': namespace,
            'trainer_namespace': '' if namespace == 'lander' else namespace,
            'vehicle_namespaces': [f'/{namespace}'],
            'weights_topic': '/ua2mdc/weights' if namespace == 'lander' else
            f'/ua2mdc/{namespace}/weights',
            'run_checkpoint_dir': run_folder})
    return runs


EPISODES = FromArgument('episodes')

SETUPS: Dict[str, Setup] = {
    'demo': Setup(
        'fly the windy lander with the shipped policy and summarise the landings',
        (Argument('namespace', 'lander', 'the vehicle namespace'),
         Argument('episodes', '5', 'landings to fly (0: until Ctrl-C)'),
         Argument('mode', 'realtime', 'realtime (50 Hz) | lockstep (as fast as the loop allows)'),
         Argument('record', '', 'an MCAP file to record the flight to ("": no recording)')),
        (NodeLaunch('policy_node', FromArgument('namespace')),
         NodeLaunch('monitor', FromArgument('namespace'), (('episodes', EPISODES),),
                    params_file=False, ends_setup=True),
         NodeLaunch('recorder', FromArgument('namespace'),
                    (('output', FromArgument('record')), ('episodes', EPISODES)),
                    params_file=False, only_if='record'),
         NodeLaunch('sim_bridge', FromArgument('namespace'),
                    (('episodes', EPISODES), ('mode', FromArgument('mode')))))),
    'train': Setup(
        'train UA2-MDC through ROS from scratch, resuming where it stopped',
        (Argument('episodes', '600', 'training episodes per run (0: until Ctrl-C)'),
         Argument('checkpoint_dir', 'trainer_checkpoints', "the trainer's folder for latest.pt, "
                  'best.pt, validation.csv and resume.pt, relative to where you start it (delete '
                  'it to start afresh); several seeds: a folder seed<seed> in it per run'),
         Argument('seeds', '0', 'one run per seed, each its own trainer, policy and vehicle '
                  '(`3,4`: two runs, in <namespace>_seed3 and <namespace>_seed4)'),
         Argument('namespace', 'lander', "the vehicle's namespace (several seeds: each run's "
                  'begins with it; on several hosts, give each host its own)'),
         Argument('config', '', "the algorithm's hyperparameters that differ from its defaults, "
                  'as JSON (`{"cvar_alpha": 0.1}`)'),
         Argument('validate_every', '50', 'validate every this many training episodes (0: '
                  'never; best.pt then by the best window of training episodes)'),
         Argument('until_safe', 'false', 'stop a run once its validation is safe twice in a '
                  'row'),
         Argument('precision', 'auto', "the updates' matmuls: bf16 where the CPU has native bf16 "
                  '(auto), or fp32 / bf16; a resumed run keeps its own')),
        (NodeLaunch('trainer_node', FromArgument('trainer_namespace'), (
            ('checkpoint_dir', FromArgument('run_checkpoint_dir')),
            ('vehicle_namespaces', FromArgument('vehicle_namespaces')),
            ('weights_topic', FromArgument('weights_topic')), ('seed', FromArgument('seed')),
            ('config', FromArgument('config')),
            ('validate_every', FromArgument('validate_every')),
            ('until_safe', FromArgument('until_safe')),
            ('precision', FromArgument('precision')))),
         NodeLaunch('policy_node', FromArgument('run_namespace'), (
             ('mode', 'explore'), ('checkpoint', 'none'), ('follow_trainer', True),
             ('weights_topic', FromArgument('weights_topic')),
             ('seed', FromArgument('stream_seed')))),
         NodeLaunch('monitor', FromArgument('run_namespace'), (('episodes', EPISODES),),
                    params_file=False, ends_setup=True),
         NodeLaunch('sim_bridge', FromArgument('run_namespace'), (
             ('episodes', EPISODES), ('mode', 'lockstep'), ('wait_for_trainer', True),
             ('seed', FromArgument('stream_seed'))))),
        runs=train_runs),
}


# parameters whose value is text (JSON), never to be read as YAML on the way to the node
TEXT_PARAMETERS = ('config',)


def resolve(value: Value, arguments: Dict[str, str]):
    return arguments[value.name] if isinstance(value, FromArgument) else value


def argument_values(setup: Setup, given: List[str]) -> Dict[str, str]:
    """Return the setup's arguments, `name:=value` items of `given` over the defaults."""
    values = {a.name: a.default for a in setup.arguments}
    for item in given:
        name, sep, value = item.partition(':=')
        if not sep or name not in values:
            raise ValueError(f"{item!r} is not one of this setup's arguments: "
                             + ', '.join(f'{n}:=...' for n in values))
        values[name] = value
    return values


def each_run(setup: Setup, arguments: Dict[str, str]) -> List[Dict[str, object]]:
    """Return the arguments of each run (ValueError: arguments that name no run)."""
    if setup.runs is None:
        return [dict(arguments)]
    return [{**arguments, **run} for run in setup.runs(arguments)]


def command_lines(setup: Setup, arguments: Dict[str, str], bin_dir: Path,
                  params_file: Path) -> List[Tuple[NodeLaunch, List[str]]]:
    """Return each started node with its command line, as `ros2 run` would start it."""
    started = []
    for run in each_run(setup, arguments):
        for node in setup.nodes:
            if node.only_if and not run[node.only_if]:
                continue
            line = [str(bin_dir / node.executable), '--ros-args']
            namespace = resolve(node.namespace, run)
            line += ['-r', f'__ns:=/{namespace.strip("/")}']
            if node.params_file:
                line += ['--params-file', str(params_file)]
            for name, value in node.parameters:
                value = resolve(value, run)
                # "" must reach the node as an empty string, not as YAML's null, and a text
                # parameter as a string, not as the YAML it may look like
                if name in TEXT_PARAMETERS and value != '':
                    value = "'" + str(value).replace("'", "''") + "'"
                line += ['-p', f'{name}:={value}' if value != '' else f'{name}:=""']
            started.append((node, line))
    return started


def installed_paths() -> Tuple[Path, Path]:
    """Return where `ros2 run` finds the executables, and the installed config/lander.yaml."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        prefix = Path(get_package_prefix(PACKAGE))
    except (PackageNotFoundError, OSError):
        raise ValueError(f'{PACKAGE} is not installed: build it and source install/setup.bash '
                         '(bash scripts/setup.sh does both)') from None
    return prefix / 'lib' / PACKAGE, prefix / 'share' / PACKAGE / 'config' / 'lander.yaml'


SIGTERM_AFTER_S = 5.0   # as ros2 launch: SIGINT, then SIGTERM after 5 s, then SIGKILL after 5
SIGKILL_AFTER_S = 5.0


def stop_all(processes, names) -> None:
    """Stop the running nodes as ros2 launch does: SIGINT, then SIGTERM, then SIGKILL."""
    import time
    for escalation, grace in ((signal.SIGINT, SIGTERM_AFTER_S), (signal.SIGTERM, SIGKILL_AFTER_S),
                              (signal.SIGKILL, 0.0)):
        running = [p for p in processes if p.poll() is None]
        if not running:
            return
        if escalation != signal.SIGINT:
            print(f"setups: {', '.join(names[p] for p in running)} still running: "
                  f'{escalation.name}', file=sys.stderr, flush=True)
        for process in running:
            process.send_signal(escalation)
        if escalation == signal.SIGKILL:
            for process in running:
                process.wait()   # reaped, so its exit code is known
            return
        end = time.monotonic() + grace
        while time.monotonic() < end and any(p.poll() is None for p in running):
            time.sleep(0.05)


def run(started: List[Tuple[NodeLaunch, List[str]]]) -> int:
    """
    Start the nodes in order; stop them once every ending node has exited, or on a signal.

    The signals: SIGINT or SIGTERM.

    Stopping is ros2 launch's: SIGINT to every node, SIGTERM to those still running after
    SIGTERM_AFTER_S, SIGKILL after SIGKILL_AFTER_S more. -> 0 when every node exited 0.
    """
    import time
    processes, names = [], {}
    stop = []
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.append(signum))
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        for node, line in started:
            process = subprocess.Popen(line)
            processes.append((node, process))
            names[process] = node.executable
        ending = [p for node, p in processes if node.ends_setup]
        while not stop and any(p.poll() is None for p in ending):
            time.sleep(0.05)
    finally:
        stop_all([p for _, p in processes], names)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    codes = {names[p]: p.returncode for _, p in processes}
    failed = {name: code for name, code in codes.items() if code != 0}
    if failed:
        print(f'setups: exit codes {failed}', file=sys.stderr)
    return 1 if failed else 0


def launch_description(name: str):
    """
    Return the setup `name` as a LaunchDescription (what its launch file returns).

    A setup of runs is expanded when launched (an OpaqueFunction: the runs depend on the
    arguments given); it shuts down once every run's ending node has exited.
    """
    import os

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
    from launch.conditions import IfCondition
    from launch.substitutions import LaunchConfiguration, NotEqualsSubstitution
    from launch_ros.actions import Node
    from launch_ros.parameter_descriptions import ParameterValue

    setup = SETUPS[name]
    params_file = os.path.join(get_package_share_directory(PACKAGE), 'config', 'lander.yaml')
    entities = [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description)
                for a in setup.arguments]

    def nodes(value, on_end):
        started = []
        for node in setup.nodes:
            parameters = [params_file] if node.params_file else []
            if node.parameters:
                parameters.append({name: ParameterValue(value(v), value_type=str)
                                   if name in TEXT_PARAMETERS else value(v)
                                   for name, v in node.parameters})
            options = {}
            if node.only_if:
                options['condition'] = IfCondition(
                    NotEqualsSubstitution(LaunchConfiguration(node.only_if), ''))
            if node.ends_setup:
                options['on_exit'] = on_end
            started.append(Node(package=PACKAGE, executable=node.executable,
                                namespace=value(node.namespace), parameters=parameters,
                                output='screen', **options))
        return started

    if setup.runs is None:
        return LaunchDescription(entities + nodes(
            lambda v: LaunchConfiguration(v.name) if isinstance(v, FromArgument) else v,
            Shutdown()))

    def start_runs(context):
        runs = each_run(setup, {a.name: context.launch_configurations[a.name]
                                for a in setup.arguments})
        if len(runs) == 1:
            on_end = Shutdown()
        else:
            ended = []

            def on_end(event, context):   # the last run's ending node: the setup ends
                ended.append(event)
                return [Shutdown()] if len(ended) == len(runs) else None
        started = []
        for run in runs:
            started += nodes(lambda v, run=run: resolve(v, run), on_end)
        return started
    return LaunchDescription(entities + [OpaqueFunction(function=start_runs)])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='setups', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('setup', choices=sorted(SETUPS))
    parser.add_argument('arguments', nargs='*', metavar='name:=value',
                        help='; '.join(f'{name}: ' + ', '.join(
                            f'{a.name} ({a.description}; default {a.default!r})'
                            for a in s.arguments) for name, s in SETUPS.items()))
    parser.add_argument('--print', action='store_true', help='print the command lines only')
    args = parser.parse_intermixed_args(argv)
    setup = SETUPS[args.setup]
    try:
        started = command_lines(setup, argument_values(setup, args.arguments), *installed_paths())
    except ValueError as error:
        print(f'setups: {error}', file=sys.stderr)
        return 2
    if args.print:
        for _, line in started:
            print(' '.join(line))
        return 0
    return run(started)


if __name__ == '__main__':
    sys.exit(main())
