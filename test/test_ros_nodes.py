# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""
Integration: the installed executables as separate processes on an isolated ROS domain.

Needs rclpy and a colcon build of this package (scripts/test.sh does both). Without them the
tests skip, except under CI (CI=true), where a missing build is a failure.
"""

import json
import os
from pathlib import Path
import random
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402, I100 -- after importorskip
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sim_bridge.windy_lander import OUTCOMES  # noqa: E402
from std_msgs.msg import Float32MultiArray, String  # noqa: E402
from ua2mdc_ros.ros.ros_messages import from_multiarray, to_float32_multiarray  # noqa: E402
from ua2mdc_ros.wire.interface import decode_segments, encode_segments, UNCERTAINTY_LABELS  # noqa

pytestmark = pytest.mark.ros

# a policy beside a trainer takes its weights only when told to, from fresh weights as in the
# train setup (a policy flying the shipped checkpoint refuses a fresh trainer's: they are older)
FOLLOW = ('-p', 'follow_trainer:=true', '-p', 'checkpoint:=none')
SINGLE = ('-p', 'checkpoint:=ua2mdc_lander')   # the single shipped policy, by name
EXECUTABLES = ('sim_bridge', 'policy_node', 'trainer_node', 'monitor', 'recorder', 'train',
               'evaluate', 'export', 'make_crowd', 'choose_policy', 'calibrate_shield',
               'show_landings', 'make_weights_key')   # setup.py's console scripts, every one


def executable_dir() -> Path:
    """Where `ros2 run ua2mdc_ros <exe>` looks: <prefix from the ament index>/lib/ua2mdc_ros."""
    from ament_index_python.packages import get_package_prefix, PackageNotFoundError
    try:
        return Path(get_package_prefix('ua2mdc_ros')) / 'lib' / 'ua2mdc_ros'
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set
        message = 'ua2mdc_ros is not installed (colcon build, then . install/setup.bash)'
        if os.environ.get('CI'):
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(scope='module')
def ros_domain(tmp_path_factory):
    """
    Give this module a private ROS domain and ROS_HOME.

    The domain holds this module's processes and its test node; ROS_HOME is where the nodes
    create and find their weights key.
    """
    os.environ['ROS_HOME'] = str(tmp_path_factory.mktemp('ros_home'))
    # unseeded on purpose: two suites on one host must not share a domain
    os.environ['ROS_DOMAIN_ID'] = str(random.randint(100, 200))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init()
    node = rclpy.create_node('ua2mdc_test_probe')
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


class Processes:
    def __init__(self, tmp_path):
        self.procs = []
        self.tmp_path = tmp_path

    def start(self, exe, *ros_args, name=None, command=None):
        """Start an installed executable (or `command`, a list) with these --ros-args."""
        log = open(self.tmp_path / f'{name or exe}.log', 'w')
        cmd = [*(command or [str(executable_dir() / exe)]), '--ros-args', *ros_args]
        env = dict(os.environ, OMP_NUM_THREADS='1')
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                cwd=self.tmp_path)
        self.procs.append((proc, log))
        return proc

    def log(self, name):
        return (self.tmp_path / f'{name}.log').read_text()

    def stop(self):
        for proc, log in self.procs:
            if proc.poll() is None:
                proc.send_signal(2)  # SIGINT, as Ctrl-C
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
            log.close()


@pytest.fixture
def processes(tmp_path, ros_domain):
    p = Processes(tmp_path)
    yield p
    p.stop()


def collect(node, topic, msg_type, qos=None):
    store = []
    qos = qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    sub = node.create_subscription(msg_type, topic, store.append, qos)
    return store, sub


def spin_until(node, condition, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
        if condition():
            return True
    return False


def heard_event(events, kind, **fields):
    """Whether the episode events collected include one of `kind` with these field values."""
    for message in events:
        event = json.loads(message.data)
        if event.get('event') == kind and all(event.get(k) == v for k, v in fields.items()):
            return True
    return False


def test_executables_are_where_ros2_run_looks():
    setup = (Path(__file__).resolve().parents[1] / 'setup.py').read_text()
    assert set(re.findall(r"'(\w+) = ua2mdc_ros\.", setup)) == set(EXECUTABLES)
    folder = executable_dir()
    for exe in EXECUTABLES:
        assert os.access(folder / exe, os.X_OK), exe


def start_setup(arguments, cwd) -> subprocess.Popen:
    """
    Start `python -m ua2mdc_ros.ros.setups <arguments>` in a session of its own.

    So that a setup that overruns is killed with every node it started (finish_setup), and none
    of them lives on in this module's domain to answer the next test's vehicle.
    """
    return subprocess.Popen([sys.executable, '-m', 'ua2mdc_ros.ros.setups', *arguments], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, OMP_NUM_THREADS='1'), start_new_session=True)


def finish_setup(setup: subprocess.Popen, timeout: float) -> str:
    """Wait for a started setup to exit; return its output. Past timeout: kill all, fail."""
    try:
        return setup.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        os.killpg(setup.pid, signal.SIGKILL)
        output = setup.communicate()[0]
        pytest.fail(f'the setup ran past {timeout} s:\n{output[-3000:]}')


def test_the_demo_setup_lands_records_and_stops_with_its_monitor(tmp_path, ros_domain):
    """Run the demo's nodes as scripts/demo.sh starts them; all exit after the summary."""
    executable_dir()  # skips where the package is not installed
    flight = tmp_path / 'flight.mcap'
    setup = start_setup(['demo', 'episodes:=2', 'mode:=lockstep', f'record:={flight}'],
                        tmp_path)
    output = finish_setup(setup, timeout=240)
    assert setup.returncode == 0, output[-3000:]
    assert 'summary of 2 landings' in output, output[-3000:]
    assert flight.stat().st_size > 10_000
    # a demo that ends as planned ends without an ERROR, a traceback or a lost log line
    for noise in ('[ERROR]', 'Traceback', 'Failed to publish log message'):
        assert noise not in output, output[-3000:]


def shipped_checkpoint(name: str = '') -> dict:
    """Return a shipped checkpoint ('': the crowd the nodes load by default), as on disk."""
    from policies.files.checkpoint import read_checkpoint
    from ua2mdc_ros.runtime.policy_loading import DEFAULT_MODEL_NAME, policy_path
    return read_checkpoint(policy_path(name, DEFAULT_MODEL_NAME))


def shipped_alarm():
    """Return the shipped checkpoint's crash alarm calibration (None: it has none)."""
    from policies.safety.alarm import calibration_from_metadata
    return calibration_from_metadata(shipped_checkpoint().get('metadata'))


def single_alpha() -> float:
    """Return the CVaR level the single policy was trained for (policy_node's default)."""
    return shipped_checkpoint('ua2mdc_lander')['config']['cvar_alpha']


@pytest.mark.slow
def test_lockstep_episodes_every_observation_answered(processes, ros_domain):
    """The shipped crowd, as the demo flies it: every observation answered, who flew counted."""
    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_domain
    uncertainty, s1 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    events, s2 = collect(node, '/lander/episode', String)
    observations, s3 = collect(node, '/lander/observation', Float32MultiArray)
    diagnostics, s4 = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('policy_node')
    # the episode can be over in a second: let this probe discover the policy's publisher
    # first, so the probe's own discovery is not what the test measures
    assert spin_until(node, lambda: s1.get_publisher_count() > 0, 30)
    # several episodes (seconds in all), so that this probe, a late third party
    # that DDS may match only after the nodes' first messages have gone, sees most of them
    episodes = 8
    bridge = processes.start('sim_bridge', '-p', f'episodes:={episodes}',
                             '-p', 'command_timeout_s:=5.0')
    assert spin_until(node, lambda: bridge.poll() is not None, 120), processes.log('sim_bridge')
    assert spin_until(node, lambda: heard_event(events, 'stop'), 10)    # its last message
    assert bridge.returncode == 0
    ends = [e for e in (__import__('json').loads(m.data) for m in events)
            if e['event'] == 'end']
    assert 1 <= len(ends) <= episodes
    for end in ends:
        assert end['outcome'] in OUTCOMES
        assert end['fallbacks'] == 0            # every observation got its command in time
        assert end['steps'] >= 10
    assert len(observations) >= 10 and len(uncertainty) >= 10
    # the shipped crowd's crash alarm, if it has a calibration: its two segments, in [0, 1]
    alarm = ['crash_risk', 'alarm'] if shipped_alarm() is not None else []
    members = shipped_checkpoint()['num_members']
    flew = []
    for msg in uncertainty:
        layout, data = from_multiarray(msg)
        assert [label for label, _ in layout] == [*UNCERTAINTY_LABELS, *alarm, 'vehicle:/lander']
        values = decode_segments(layout, data, UNCERTAINTY_LABELS)
        assert all(np.isfinite(v).all() for v in values.values())
        for label in alarm:
            assert 0.0 <= values[label][0] <= 1.0
        assert values['member_spread'][0] > 0.0   # several members never agree exactly
        flew.append(values['member'][0])
    assert set(flew) <= set(range(-1, members))
    # /diagnostics counts the decisions by who flew them: every one of them, once
    assert spin_until(node, lambda: diagnostics_values(diagnostics, 'ua2mdc: policy_node'), 10)
    status = diagnostics_values(diagnostics, 'ua2mdc: policy_node')
    by_who = {k: int(float(v)) for k, v in status.items() if k.startswith('decisions_by_')}
    assert by_who and sum(by_who.values()) == int(float(status['decisions']))
    # its rule is its file's: a run-time change of a decision setting is refused, with why
    refused = set_parameter(node, '/lander/policy_node/set_parameters', 'alpha', 0.5)
    assert not refused.successful and 'travels in its file' in refused.reason
    for sub in (s1, s2, s3, s4):
        node.destroy_subscription(sub)


def set_parameter(node, service, name, value):
    client = node.create_client(SetParameters, service)
    assert client.wait_for_service(timeout_sec=20)
    if isinstance(value, bool):
        parameter = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    else:
        parameter = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    request = SetParameters.Request(parameters=[Parameter(name=name, value=parameter)])
    future = client.call_async(request)
    assert spin_until(node, future.done, 10)
    node.destroy_client(client)
    return future.result().results[0]


def test_policy_in_a_namespace_survives_bad_input_and_takes_alpha_at_run_time(
        processes, ros_domain):
    """A vehicle of our own (this test) speaks to a policy remapped to /rover."""
    node = ros_domain
    from diagnostic_msgs.msg import DiagnosticArray
    # a long input timeout: the watchdog's fallback is not what this test is about
    processes.start('policy_node', '-r', '__ns:=/rover', *SINGLE, '-p', 'input_timeout_s:=60.0')
    commands, s1 = collect(node, '/rover/command', Float32MultiArray)
    uncertainty, s2 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    diagnostics, s3 = collect(node, '/diagnostics', DiagnosticArray)
    pub = node.create_publisher(Float32MultiArray, '/rover/observation',
                                QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    assert spin_until(node, lambda: pub.get_subscription_count() > 0, 30)

    def send(values, label='observation'):
        pub.publish(to_float32_multiarray(*encode_segments([(label, values)])))

    def bad_inputs():
        return int(diagnostics_values(diagnostics, 'ua2mdc: policy_node').get('bad_inputs', 0))

    good = np.zeros(8, dtype=np.float32)
    send(good)
    assert spin_until(node, lambda: len(commands) >= 1, 20)
    # malformed input: wrong size, NaN, wrong label -- each counted, no command, node stays up
    # (one at a time: the observation queue keeps the newest only)
    for count, (bad, label) in enumerate(((np.zeros(5), 'observation'),
                                          (np.array([np.nan] * 8), 'observation'),
                                          (good, 'speed')), start=1):
        send(bad, label)
        assert spin_until(node, lambda: bad_inputs() >= count, 20), processes.log('policy_node')
    assert len(commands) == 1
    result = set_parameter(node, '/rover/policy_node/set_parameters', 'alpha', 0.5)
    assert result.successful
    rejected = set_parameter(node, '/rover/policy_node/set_parameters', 'alpha', 0.0)
    assert not rejected.successful
    send(good)
    assert spin_until(node, lambda: len(commands) >= 2 and len(uncertainty) >= 2, 20)
    last = decode_segments(*from_multiarray(uncertainty[-1]), UNCERTAINTY_LABELS)
    assert last['alpha'][0] == pytest.approx(0.5)
    for sub in (s1, s2, s3):
        node.destroy_subscription(sub)
    node.destroy_publisher(pub)


def test_a_policy_takes_weights_only_on_its_trainers_weights_topic(processes, ros_domain):
    """Several trainers on one domain ship on their own `weights_topic`: none reaches another."""
    node = ros_domain
    processes.start('trainer_node', '-p', 'checkpoint_dir:=none', '-p',
                    'publish_every_updates:=20', '-p', 'weights_topic:=/run_a/weights',
                    name='trainer_a')
    processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW, '-p',
                    'weights_topic:=/run_a/weights', name='policy_a')
    # another run's policy, on the default topic, which no trainer here ships on
    processes.start('policy_node', '-r', '__ns:=/other', '-p', 'mode:=explore', *FOLLOW,
                    name='policy_other')
    processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0')
    assert spin_until(node, lambda: 'adopted weights version' in processes.log('policy_a'),
                      120), processes.log('policy_a')
    assert node.count_publishers('/run_a/weights') == 1
    assert node.count_publishers('/ua2mdc/weights') == 0
    other = processes.log('policy_other')
    assert 'adopted' not in other and 'weights refused' not in other, other


@pytest.mark.slow
def test_trainer_learns_from_transitions_and_policy_adopts_weights(processes, ros_domain):
    node = ros_domain
    uncertainty, s1 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    training, s2 = collect(node, '/ua2mdc/training', Float32MultiArray)
    processes.start('trainer_node', '-p', 'publish_every_updates:=20', '-p',
                    'buffer_size:=20000', '-p', 'checkpoint_dir:=ckpt', '-p',
                    'checkpoint_every_updates:=20')
    processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW)
    processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0')

    def version():
        if not uncertainty:
            return 0
        return decode_segments(*from_multiarray(uncertainty[-1]),
                               UNCERTAINTY_LABELS)['weights_version'][0]
    assert spin_until(node, lambda: version() >= 20, 150), processes.log('trainer_node')
    # fresh weights, then a trainer's: no calibration, so no crash alarm segments
    assert not any(d.label in ('crash_risk', 'alarm') for m in uncertainty for d in m.layout.dim)

    def stats():
        return dict(zip([d.label for d in training[-1].layout.dim], training[-1].data)) \
            if training else {}
    # statistics go out at 1 Hz: wait for one sent after those updates
    assert spin_until(node, lambda: stats().get('updates', 0) >= 20, 10)
    assert stats()['transitions'] >= 128 and stats()['buffer_size'] == stats()['transitions']
    # the learner writes the checkpoint after it ships those weights: it may still be writing
    resume = processes.tmp_path / 'ckpt' / 'resume.pt'
    assert spin_until(node, resume.exists, 30), processes.log('trainer_node')
    for sub in (s1, s2):
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_recorded_flight_holds_every_command_and_uncertainty_in_order(processes, ros_domain):
    """A lock-step flight recorded to MCAP and read back with the file's own schemas."""
    from ua2mdc_ros.logs.recording import landing_lines, read_flight, segments_of
    episodes = 2
    processes.start('recorder', '-p', 'output:=flight.mcap', '-p', f'episodes:={episodes}')
    # once the bridge has finished, the policy's watchdog would publish a fallback command
    # (one without an uncertainty message) while the recorder drains: not in this flight
    processes.start('policy_node', '-p', 'input_timeout_s:=60.0')
    node = ros_domain
    # the recorder must have matched the policy's publishers before the first decision: the
    # policy cannot know of a recorder, so this waits until the recorder says it hears them
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)

    def recorder_hears(*topics):
        heard = [kv.value.split() for m in diagnostics for st in m.status
                 if st.name == 'ua2mdc: recorder' for kv in st.values
                 if kv.key == 'topics_with_publishers']
        return bool(heard) and all(t in heard[-1] for t in topics)
    assert spin_until(node, lambda: recorder_hears('/lander/command', '/ua2mdc/uncertainty'),
                      60), processes.log('recorder')
    # the bridge flies one landing more than the recorder records: it stops at its second. It
    # begins only once two readers (the policy, the recorder) listen to its observation, so the
    # recording holds the flight from its first event and observation, however slow discovery
    # is on a loaded machine (issue 44.10)
    bridge = processes.start('sim_bridge', '-p', f'episodes:={episodes + 1}', '-p',
                             'command_timeout_s:=5.0', '-p', 'wait_for_readers:=2')
    assert spin_until(node, lambda: bridge.poll() is not None, 180), processes.log('sim_bridge')
    recorder = processes.procs[0][0]
    # it stops once it has both episodes' ends and has written the file; on a busy machine that
    # can take a while, and a recorder still running is shown with its log, not a traceback
    assert spin_until(node, lambda: recorder.poll() is not None, 60), processes.log('recorder')
    assert recorder.returncode == 0, processes.log('recorder')
    node.destroy_subscription(s1)

    records = list(read_flight(processes.tmp_path / 'flight.mcap'))
    by_topic = {}
    for record in records:
        by_topic.setdefault(record.topic, []).append(record)
    assert [r.time_ns for r in records] == sorted(r.time_ns for r in records)
    ends = [e for e in (json.loads(r.message.data) for r in by_topic['/lander/episode'])
            if e['event'] == 'end']
    assert len(ends) == episodes and all(e['fallbacks'] == 0 for e in ends)
    assert 'sent after landing 2 not recorded' in processes.log('recorder')
    steps = sum(e['steps'] for e in ends)
    transitions = [segments_of(r.message) for r in by_topic['/lander/transition']]
    commands = [segments_of(r.message)['command'] for r in by_topic['/lander/command']]
    # every decision: one command per step (the last observation may get an answer too),
    # one uncertainty message per command
    assert len(commands) - steps in (0, 1)
    assert len(by_topic['/ua2mdc/uncertainty']) == len(commands)
    # in order: lock-step, the k-th command is the action of the k-th transition, from the
    # first: the bridge began once it had matched the recorder
    assert commands[:steps] == [t['action'] for t in transitions]
    first_event = json.loads(by_topic['/lander/episode'][0].message.data)
    assert first_event['event'] == 'start' and first_event['episode'] == 1
    assert len(by_topic['/lander/observation']) >= steps   # one per step, and each first one
    assert '/lander/observation' in by_topic and '/lander/odom' in by_topic
    assert '/lander/conditions' in by_topic
    # the recorder's own status is on /diagnostics (and so in its recording)
    statuses = [s for r in by_topic['/diagnostics'] for s in r.message.status]
    assert any(s.name == 'ua2mdc: recorder' for s in statuses)
    lines = landing_lines(processes.tmp_path / 'flight.mcap')
    assert len(lines) == episodes + 1 and lines[-1].startswith(f'summary of {episodes}')


def fly_lockstep(processes, node, episodes, *policy_args, name):
    """Lock-step flight of `episodes` with a policy node; -> the bridge's end events."""
    events, sub = collect(node, '/lander/episode', String)
    assert spin_until(node, lambda: sub.get_publisher_count() == 0, 10)  # earlier bridge gone
    # the bridge first: it waits for a policy, and this node hears its first episode's end
    # only once discovery has matched them (a busy machine can take longer than an episode)
    bridge = processes.start('sim_bridge', '-p', f'episodes:={episodes}', '-p',
                             'command_timeout_s:=5.0', name=f'bridge_{name}')
    assert spin_until(node, lambda: sub.get_publisher_count() > 0, 30)
    policy = processes.start('policy_node', *policy_args, name=f'policy_{name}')
    watch, s1 = collect(node, '/lander/command', Float32MultiArray)
    assert spin_until(node, lambda: bridge.poll() is not None, 180), \
        processes.log(f'bridge_{name}')
    assert spin_until(node, lambda: heard_event(events, 'stop'), 10)    # its last message
    policy.send_signal(2)
    policy.wait(10)
    for s in (sub, s1):
        node.destroy_subscription(s)
    return [e for e in (json.loads(m.data) for m in events) if e['event'] == 'end']


@pytest.mark.slow
@pytest.mark.parametrize('policy', [
    ('-p', 'checkpoint:=ua2mdc_lander', '-p', 'num_candidates:=1'),   # noise-free action only
    (),                                                                 # the shipped crowd
], ids=['single', 'crowd'])
def test_onnx_backend_flies_the_same_landings_as_torch(processes, ros_domain, policy):
    """
    Deployment with no random draw, on the same episodes.

    The single policy's noise-free action alone (num_candidates 1), and the shipped crowd (its
    decision draws nothing). No random draw, but two float32 implementations: their commands
    differ in the last bits (within 1e-6 of each other on the single policy;
    test_onnx_backend.py holds both to a float64 referee), and the lander's contact dynamics
    amplify that within a few steps, so the flights are not bit for bit the same (measured on
    the single policy's first three episodes: the same outcomes, one episode landed after a
    919-step hover where torch's landed in 213, returns 0.1-53 apart, means 22 apart). Both must
    fly the same conditions without a fallback or a bad command, end each episode the same way
    and earn about the same mean return.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    pytest.importorskip('onnxruntime')
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    runs = {backend: fly_lockstep(processes, node, 3, '-p', f'backend:={backend}', *policy,
                                  name=backend)
            for backend in ('torch', 'onnx')}
    assert len(runs['torch']) == len(runs['onnx']) == 3
    for torch_end, onnx_end in zip(runs['torch'], runs['onnx']):
        assert torch_end['fallbacks'] == onnx_end['fallbacks'] == 0
        conditions = ('episode', 'wind_power', 'turbulence_power')
        assert [torch_end[k] for k in conditions] == [onnx_end[k] for k in conditions]
        assert torch_end['outcome'] == onnx_end['outcome']
    mean_return = {b: np.mean([end['return'] for end in ends]) for b, ends in runs.items()}
    assert mean_return['torch'] == pytest.approx(mean_return['onnx'], abs=30.0)
    # every decision was the policy's own: none replaced by the fallback as out of bounds
    bad = {kv.value for msg in diagnostics for status in msg.status
           if status.name == 'ua2mdc: policy_node' for kv in status.values
           if kv.key == 'bad_commands'}
    assert bad == {'0'}, bad
    node.destroy_subscription(sub)
    assert 'onnx backend' in processes.log('policy_onnx')


def diagnostics_values(messages, name):
    """Return the newest /diagnostics status of `name` as a dict (values, plus 'level')."""
    for msg in reversed(messages):
        for status in msg.status:
            if status.name == name:
                return {'level': int.from_bytes(status.level, 'little')
                        if isinstance(status.level, bytes) else int(status.level),
                        **{kv.key: kv.value for kv in status.values}}
    return {}


def call_service(node, srv_type, service, request):
    client = node.create_client(srv_type, service)
    assert client.wait_for_service(timeout_sec=20), service
    future = client.call_async(request)
    # a node serves once it spins: after its start (a checkpoint, a warm-up) on a loaded machine
    assert spin_until(node, future.done, 30), service
    node.destroy_client(client)
    return future.result()


def test_a_malformed_parameter_request_is_refused_not_fatal(processes, ros_domain):
    """
    Issue 44.1: a ParameterValue of an unknown type raised out of rclpy and ended the node.

    Each node answers it with a refusal, counted; the good parameter of the same request before
    it stands; the node goes on, and answers the next request.
    """
    from rcl_interfaces.srv import SetParametersAtomically
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    nodes = {'/lander/policy_node': ('policy_node', SINGLE),
             '/trainer_node': ('trainer_node', ('-p', 'checkpoint_dir:=none')),
             '/lander/sim_bridge': ('sim_bridge', ('-p', 'episodes:=0'))}
    started = {service: processes.start(exe, *args) for service, (exe, args) in nodes.items()}
    bad = Parameter(name='alpha', value=ParameterValue(type=99))
    good = Parameter(name='alpha', value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                        double_value=0.5))
    for service, process in started.items():
        answer = call_service(node, SetParameters, f'{service}/set_parameters',
                              SetParameters.Request(parameters=[good, bad]))
        assert len(answer.results) == 2 and not answer.results[1].successful
        assert 'malformed request' in answer.results[1].reason
        atomic = call_service(node, SetParametersAtomically,
                              f'{service}/set_parameters_atomically',
                              SetParametersAtomically.Request(parameters=[bad]))
        assert not atomic.result.successful and 'malformed' in atomic.result.reason
        assert process.poll() is None, processes.log(nodes[service][0])
        # still serving: the next well-formed request gets its answer
        again = set_parameter(node, f'{service}/set_parameters', 'use_sim_time', True)
        assert not again.successful and 'read-only' in again.reason
    policy_alpha = call_service(node, SetParameters, '/lander/policy_node/set_parameters',
                                SetParameters.Request(parameters=[good]))
    assert policy_alpha.results[0].successful      # the policy's alpha is a run-time setting
    for name in ('policy_node', 'trainer_node', 'sim_bridge'):   # sim_bridge's: issue 44.8
        assert spin_until(node, lambda: int(float(diagnostics_values(
            diagnostics, f'ua2mdc: {name}').get('parameter_changes_refused', 0))) >= 2, 20), \
            processes.log(name)
    node.destroy_subscription(sub)


def test_every_refused_parameter_change_is_counted_and_warned(processes, ros_domain):
    """Issue 44.8: the refusals rclpy made itself (read-only, range, type, NaN, undeclared)."""
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('policy_node', *SINGLE)
    service = '/lander/policy_node/set_parameters'

    def value(kind, **fields):
        return ParameterValue(type=kind, **fields)
    attempts = [('checkpoint', value(ParameterType.PARAMETER_STRING, string_value='x.pt')),
                ('alpha', value(ParameterType.PARAMETER_DOUBLE, double_value=5.0)),
                ('alpha', value(ParameterType.PARAMETER_STRING, string_value='high')),
                ('alpha', value(ParameterType.PARAMETER_DOUBLE, double_value=float('nan'))),
                ('not_a_parameter', value(ParameterType.PARAMETER_DOUBLE, double_value=1.0))]
    for name, parameter in attempts:
        answer = call_service(node, SetParameters, service, SetParameters.Request(
            parameters=[Parameter(name=name, value=parameter)]))
        assert not answer.results[0].successful, name

    def refused():
        status = diagnostics_values(diagnostics, 'ua2mdc: policy_node')
        return int(float(status.get('parameter_changes_refused', -1)))
    assert spin_until(node, lambda: refused() == len(attempts), 20), refused()
    assert processes.log('policy_node').count('parameter change refused') >= len(attempts)
    node.destroy_subscription(sub)


def test_malformed_samples_are_counted_refusals_not_callback_errors(processes, ros_domain):
    """Issue 44.7: bad CDR on the trainer's raw subscriptions was a callback error, uncounted."""
    from ua2mdc_ros.ros.node_helpers import EVENT_QOS, TRANSITION_QOS
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('trainer_node', '-p', 'checkpoint_dir:=none')
    raw = {topic: node.create_publisher(msg_type, f'/lander/{topic}', qos)
           for topic, msg_type, qos in (('transition', Float32MultiArray, TRANSITION_QOS),
                                        ('episode', String, EVENT_QOS))}
    assert spin_until(node, lambda: all(p.get_subscription_count() for p in raw.values()), 30)
    for _ in range(5):   # the readers keep 10000 transitions and 100 events: none is dropped
        for publisher in raw.values():
            publisher.publish(b'\x00\x01\x00\x00' + b'\xff' * 12)   # a header, then no CDR

    def counted():
        lander = diagnostics_values(diagnostics, 'ua2mdc: trainer_node /lander')
        return lander and float(lander['refused']) >= 5 and float(lander['events_refused']) >= 5
    assert spin_until(node, counted, 20), processes.log('trainer_node')
    overall = diagnostics_values(diagnostics, 'ua2mdc: trainer_node')
    assert float(overall['callback_errors']) == 0
    assert 'malformed' in processes.log('trainer_node')
    for publisher in raw.values():
        node.destroy_publisher(publisher)
    node.destroy_subscription(sub)


@pytest.mark.slow
def test_the_policy_counts_malformed_samples_and_keeps_no_memory_of_huge_ones(
        processes, ros_domain):
    """
    Issue 44.7 and 44.8 on the policy: bad CDR is counted, and huge messages leave nothing.

    Its observation reader was typed (bad CDR vanished uncounted); a 100 MB weights message
    left it 96 MB larger for good, five 4 MB observations 19 MB. Now each is a counted refusal
    and its resident memory comes back within 10 MB of where it was.
    """
    from std_msgs.msg import UInt8MultiArray
    from ua2mdc_ros.ros.node_helpers import CONTROL_QOS, EVENT_QOS, LATCHED_QOS
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    policy = processes.start('policy_node', '-p', 'checkpoint:=none', '-p', 'follow_trainer:=true')
    publishers = {topic: node.create_publisher(msg_type, topic, qos) for topic, msg_type, qos in (
        ('/lander/observation', Float32MultiArray, CONTROL_QOS),
        ('/lander/episode', String, EVENT_QOS),
        ('/ua2mdc/weights', UInt8MultiArray, LATCHED_QOS))}
    try:
        def status():
            return diagnostics_values(diagnostics, 'ua2mdc: policy_node')

        def resident_mb():
            for line in open(f'/proc/{policy.pid}/status'):
                if line.startswith('VmRSS'):
                    return int(line.split()[1]) / 1024
        assert spin_until(node, lambda: status() and all(
            p.get_subscription_count() for p in publishers.values()), 60)
        before = resident_mb()
        for index in range(5):
            for publisher in publishers.values():
                publisher.publish(b'\x00\x01\x00\x00' + b'\xff' * 12)   # a header, no CDR
            assert spin_until(node, lambda: float(status()['bad_inputs']) >= 2 * (index + 1),
                              20), processes.log('policy_node')
        assert spin_until(node, lambda: float(status()['weights_refused_malformed']) >= 5, 20)
        huge_weights = UInt8MultiArray()
        huge_weights.data = bytes(100_000_000)
        publishers['/ua2mdc/weights'].publish(huge_weights)
        huge_observation = Float32MultiArray()
        huge_observation.data = [0.0] * 1_000_000
        for count in range(5):
            publishers['/lander/observation'].publish(huge_observation)
            assert spin_until(node, lambda: float(status()['bad_inputs']) >= 11 + count, 30)
        assert spin_until(node, lambda: float(status()['weights_refused_malformed']) >= 6, 30)
        assert spin_until(node, lambda: resident_mb() <= before + 10, 30), (before,
                                                                            resident_mb())
        assert float(status()['callback_errors']) == 0
        assert 'refused unread' in processes.log('policy_node')
        assert policy.poll() is None
    finally:
        for publisher in publishers.values():
            node.destroy_publisher(publisher)
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_hostile_neighbour_changes_nothing_and_kills_nothing(processes, ros_domain, tmp_path):
    """
    A rogue process on the domain floods every input.

    The nodes survive, refuse and count it all, adopt only the trainer's signed weights, and store
    and command nothing bad.
    """
    import sys

    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_domain
    uncertainty, s1 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    training, s2 = collect(node, '/ua2mdc/training', Float32MultiArray)
    diagnostics, s3 = collect(node, '/diagnostics', DiagnosticArray)
    trainer = processes.start('trainer_node', '-p', 'publish_every_updates:=50', '-p',
                              'buffer_size:=20000', '-p', 'checkpoint_dir:=ckpt')
    policy = processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW)
    # paced, so the trainer keeps up with the bridge and sees the rogue's transitions too
    bridge = processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0', '-p',
                             'max_unlearned:=4')
    monitor = processes.start('monitor')
    from std_msgs.msg import UInt8MultiArray
    from ua2mdc_ros.ros.node_helpers import LATCHED_QOS
    shipped, s4 = collect(node, '/ua2mdc/weights', UInt8MultiArray, LATCHED_QOS)
    # the rogue replays the trainer's weights: it starts once they are out (a loaded machine
    # takes a while to start a trainer), and the policy flies
    assert spin_until(node, lambda: shipped and len(uncertainty) > 50, 120), \
        processes.log('trainer_node') + processes.log('policy_node')
    rogue_log = open(tmp_path / 'rogue.log', 'w')
    rogue = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name('rogue_neighbour.py')), '15'],
        stdout=subprocess.PIPE, stderr=rogue_log, text=True,
        env=dict(os.environ, ROS_HOME=str(tmp_path / 'rogue_home')))   # not the nodes' key
    assert spin_until(node, lambda: rogue.poll() is not None, 90)
    sent = json.loads(rogue.stdout.read())
    assert sent['replayed'] and sent['weights'] > 0

    # the last statistics and diagnostics: a loaded machine may take a while to drain
    def trainer_counted():
        status = diagnostics_values(diagnostics, 'ua2mdc: trainer_node')
        return float(status.get('rejected_transitions', 0)) >= sent['transition'] * 0.9
    assert spin_until(node, trainer_counted, 30.0), \
        (sent, diagnostics_values(diagnostics, 'ua2mdc: trainer_node'),
         processes.log('trainer_node')[-3000:])
    for proc in (trainer, policy, bridge, monitor):
        assert proc.poll() is None, 'a node died'

    versions = {decode_segments(*from_multiarray(m), UNCERTAINTY_LABELS)['weights_version'][0]
                for m in uncertainty}
    for msg in uncertainty:
        values = decode_segments(*from_multiarray(msg), UNCERTAINTY_LABELS)
        assert all(np.isfinite(v).all() for v in values.values())
    # every refusal counted; weights and observations travel keep-last-1 (only the newest
    # matters), so DDS itself drops most of a burst of them before the node sees it
    policy_status = diagnostics_values(diagnostics, 'ua2mdc: policy_node')
    trainer_status = diagnostics_values(diagnostics, 'ua2mdc: trainer_node')
    rounds = sent['weights'] // 6
    assert int(policy_status['weights_refused']) >= rounds / 2
    assert int(policy_status['bad_inputs']) >= rounds / 2
    assert int(policy_status['bad_commands']) == 0
    assert float(trainer_status['rejected_transitions']) >= sent['transition'] * 0.9
    # refused and counted, every one: no callback failed on what it received
    assert int(policy_status['callback_errors']) == int(trainer_status['callback_errors']) == 0
    for proc in (trainer, policy, bridge, monitor):
        proc.send_signal(2)
        assert proc.wait(20) == 0
    # no forged weights flew: every version the policy reported is one the trainer shipped
    from policies.files.checkpoint import read_resume_state
    state = read_resume_state(processes.tmp_path / 'ckpt' / 'resume.pt')
    assert 1 < max(versions) <= state['trainer']['weights_version'] < 10**9
    # nothing bad in the replay memory the trainer saved at shutdown
    buffer = state['training']['buffer']
    for name in ('obs', 'next_obs', 'reward', 'action'):
        values = buffer[name].numpy()
        assert np.all(np.isfinite(values)) and np.all(np.abs(values) <= 1e4), name
    assert np.all(np.abs(buffer['action'].numpy()) <= 1.0)
    assert 'rejected' in processes.log('sim_bridge')
    for sub in (s1, s2, s3):
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_genuine_weights_fly_through_a_flood_of_forged_ones(processes, ros_domain):
    """
    Issue 44.2: genuine shipments fly while 2,000 forged weights a second arrive.

    Each of five flies, at most one of them only when shipped again (as a trainer ships again).

    Before, the policy's weights reader held one sample, and forged ones pushed genuine ones
    out before it read them (6 of 33 shipments flown at 1,000 forged a second). The forged
    messages it read are counted, not lost in silence.
    """
    from policies.files.checkpoint import checkpoint_dict, make_agent, POLICY_NETWORKS, to_bytes
    from std_msgs.msg import UInt8MultiArray
    from ua2mdc_ros.ros.node_helpers import LATCHED_QOS
    from ua2mdc_ros.ros.ros_messages import to_uint8_multiarray
    from ua2mdc_ros.wire.weights_auth import load_or_create_key, sign_weights, WeightsVersion
    node = ros_domain
    key = load_or_create_key()[0]   # the nodes' default key, in this module's ROS_HOME
    body = to_bytes(checkpoint_dict(make_agent('ua2mdc', 8, [-1.0, -1.0], [1.0, 1.0]), {},
                                    POLICY_NETWORKS))
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('policy_node', '-p', 'checkpoint:=none', '-p', 'follow_trainer:=true')
    # latched and signed with the module's key: destroyed however the test ends, or the next
    # test's policy would adopt these weights
    weights_pub = node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', LATCHED_QOS)
    try:
        def policy(value):
            return float(diagnostics_values(diagnostics, 'ua2mdc: policy_node').get(value, -1))
        assert spin_until(node, lambda: weights_pub.get_subscription_count() > 0 and
                          policy('weights_version') == 0, 60), processes.log('policy_node')
        refused_before = policy('weights_refused_signature')
        forger = processes.start('forger', command=[
            sys.executable, str(Path(__file__).with_name('rogue_neighbour.py')),
            '--forged-weights', '2000', '15'])
        assert spin_until(node, lambda: 'flooding' in processes.log('forger'), 60)
        run = time.time_ns()
        resent = 0
        for counter in range(1, 6):
            shipment = to_uint8_multiarray(
                *sign_weights(key, WeightsVersion(run, counter), 100 * counter, body))
            weights_pub.publish(shipment)
            # a stall of the policy longer than its reader's depth of forged messages (16 ms at
            # this rate, a scheduler's hiccup on two cores) can push one shipment out; a trainer
            # ships again, so does this test, once, and counts it
            if not spin_until(node, lambda: policy('weights_version') == counter, 5):
                resent += 1
                weights_pub.publish(shipment)
            assert spin_until(node, lambda: policy('weights_version') == counter, 5), \
                f'shipment {counter} not flown: ' + processes.log('policy_node')[-2000:]
        assert resent <= 1, f'{resent} of 5 shipments pushed out by the flood'
        assert spin_until(node, lambda: forger.poll() is not None, 30)
        forged = json.loads(processes.log('forger').strip().splitlines()[-1])['sent']
        assert forged > 5000
        spin_until(node, lambda: policy('weights_refused_signature') - refused_before >=
                   forged / 2, 10)
        assert policy('weights_refused_signature') - refused_before >= forged / 2
    finally:
        node.destroy_publisher(weights_pub)
        node.destroy_subscription(s1)


@pytest.mark.slow
def test_trainer_killed_at_a_random_moment_resumes_and_the_vehicle_flies_on(
        processes, ros_domain):
    """
    Kill -9 of the trainer.

    The paced bridge steps on at full rate after its hold timeout, the restarted trainer resumes
    from its last timed checkpoint, and the policy takes the new run's weights (a later run is
    newer, whatever the counters).
    """
    import re
    node = ros_domain
    observations, s1 = collect(node, '/lander/observation', Float32MultiArray)
    uncertainty, s2 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    trainer_args = ('-p', 'publish_every_updates:=100', '-p', 'buffer_size:=20000', '-p',
                    'checkpoint_dir:=ckpt', '-p', 'checkpoint_every_s:=2.0')
    trainer = processes.start('trainer_node', *trainer_args, name='trainer_first')
    processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW)
    processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0', '-p', 'max_unlearned:=4')
    resume = processes.tmp_path / 'ckpt' / 'resume.pt'
    assert spin_until(node, resume.exists, 120), processes.log('trainer_first')
    assert 'a weaker rule than validation' in processes.log('trainer_first')   # best.pt's
    # killed at an arbitrary step after its first checkpoint (seeded: the same step each run)
    kill_after = len(observations) + random.Random(765).randint(25, 150)
    assert spin_until(node, lambda: len(observations) >= kill_after, 60)
    trainer.send_signal(signal.SIGKILL)
    trainer.wait(10)
    killed_at = len(observations)
    # the hold timeout is 10 s: then the bridge must step on at full rate, not crawl
    assert spin_until(node, lambda: len(observations) - killed_at > 200, 16.0), \
        'the bridge crawled without its trainer'
    version_before = max(decode_segments(*from_multiarray(m), UNCERTAINTY_LABELS)
                         ['weights_version'][0] for m in uncertainty)
    count_before = len(uncertainty)
    processes.start('trainer_node', *trainer_args, name='trainer_second')
    assert spin_until(node, lambda: 'resumed from' in processes.log('trainer_second'), 60), \
        processes.log('trainer_second')
    resumed = re.search(r'resumed from \S+: (\d+) updates, (\d+) transitions',
                        processes.log('trainer_second'))
    assert int(resumed.group(1)) > 0 and int(resumed.group(2)) >= 128

    checked = [count_before]   # each message decoded once: the node must keep up with them

    def newer_weights_flying():
        newer = any(decode_segments(*from_multiarray(m), UNCERTAINTY_LABELS)['weights_version'][0]
                    > version_before for m in uncertainty[checked[0]:])
        checked[0] = len(uncertainty)
        return newer
    assert spin_until(node, newer_weights_flying, 120), processes.log('policy_node')
    assert 'not newer' not in processes.log('policy_node')
    for sub in (s1, s2):
        node.destroy_subscription(sub)


@pytest.mark.parametrize('exe,args,expected', [
    ('policy_node', ('-p', 'checkpoint:=missing.pt'), 'missing.pt'),
    ('policy_node', ('-p', 'fallback_command:=[5.0, 0.0]'), 'fallback_command'),
    ('policy_node', ('-p', 'backend:=onnx', '-p', 'checkpoint:=none'), 'onnx'),
    ('trainer_node', ('-p', 'algorithm:=ppo'), 'ppo'),
    ('sim_bridge', ('-p', 'wait_for_trainer:=true', '-p', 'max_unlearned:=0'),
     'wait_for_trainer'),
    # the shipped policy is for 8 observations: a size set to another is named as such
    ('policy_node', ('-p', 'observation_size:=5'), 'the parameters observation_size'),
    ('policy_node', ('-p', 'weights_key_file:=typo.key'), 'does not exist'),
    # issue 44.11: a traceback, and a typo ignored in silence
    ('trainer_node', ('-p', 'vehicle_namespaces:=[]'), 'lists no vehicle'),
    ('trainer_node', ('-p', 'checkpoint_dir:=/proc/no_such/folder'), 'cannot be written'),
    ('trainer_node', ('-p', 'checkpoint_dir:=none', '-p', 'foo:=1'), 'unknown parameter foo'),
    ('policy_node', ('-p', 'checkpoit:=x.pt'), 'unknown parameter checkpoit'),
    # the shipped crowd flies deployed only
    ('policy_node', ('-p', 'mode:=explore'), 'deployed only'),
    # a relative weights topic would land in the node's namespace, where no trainer ships
    ('trainer_node', ('-p', 'checkpoint_dir:=none', '-p', 'weights_topic:=weights'),
     'absolute name'),
    ('policy_node', (*FOLLOW, '-p', 'weights_topic:=weights'), 'absolute name'),
])
def test_a_set_up_mistake_ends_a_node_with_one_line(processes, ros_domain, exe, args,
                                                    expected):
    proc = processes.start(exe, *args, name='mistake')
    assert proc.wait(60) == 2
    lines = [line for line in processes.log('mistake').splitlines()
             if line.strip() and not line.startswith('[INFO]')]
    assert len(lines) == 1 and lines[0].startswith(f'{exe}: ') and expected in lines[0], lines


def resident_mb(pid):
    """Return the VmRSS of a process and its descendants, MB (Linux)."""
    total, pending = 0, [pid]
    while pending:
        current = pending.pop()
        for task in Path(f'/proc/{current}/task').iterdir():
            pending.extend(int(c) for c in (task / 'children').read_text().split())
        status = Path(f'/proc/{current}/status').read_text()
        total += int(next(line for line in status.splitlines()
                          if line.startswith('VmRSS:')).split()[1])
    return total / 1024.0


@pytest.mark.slow
def test_a_flood_of_huge_transitions_is_refused_unread(processes, ros_domain):
    """
    10 s of 400 KB transition messages.

    Refused by size before they are deserialised, all counted, nothing stored, the trainer alive
    and its memory flat (344 -> 345 MB measured at about 80 messages a second). At a rate faster
    than the node takes messages (about 250 a second, 100 MB/s) it still grew by about 290 MB: DDS
    fills the reader's 2000-sample history, which rclpy's QoS cannot bound by size.
    """
    node = ros_domain
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)
    trainer = processes.start('trainer_node', '-p', 'buffer_size:=20000', '-p',
                              "checkpoint_dir:=''")
    assert spin_until(node, lambda: len(training) > 0, 60), processes.log('trainer_node')
    before = resident_mb(trainer.pid)
    from ua2mdc_ros.ros.node_helpers import TRANSITION_QOS
    pub = node.create_publisher(Float32MultiArray, '/lander/transition', TRANSITION_QOS)
    assert spin_until(node, lambda: pub.get_subscription_count() > 0, 30)
    huge = to_float32_multiarray(*encode_segments([('obs', np.zeros(100_000))]))  # 400 KB
    # 100 messages a second (40 MB/s): a flood the node can take message by message; faster,
    # DDS's keep-last history overwrites samples before any reader sees them
    sent, end = 0, time.monotonic() + 10.0
    while time.monotonic() < end:
        pub.publish(huge)
        sent += 1
        rclpy.spin_once(node, timeout_sec=0.01)

    def latest():
        return dict(zip([d.label for d in training[-1].layout.dim], training[-1].data))
    assert spin_until(node, lambda: latest()['rejected_transitions'] >= 0.9 * sent, 30), \
        (latest()['rejected_transitions'], sent)
    after = resident_mb(trainer.pid)
    stats = latest()
    assert trainer.poll() is None
    assert stats['rejected_transitions'] >= 0.9 * sent and stats['transitions'] == 0
    assert after - before < 50, f'trainer RSS {before:.0f} -> {after:.0f} MB, {sent} sent'
    node.destroy_publisher(pub)
    node.destroy_subscription(s1)


# -- any vehicle, many vehicles --------------------------------------------------------------
def training_stats(messages):
    """Return the newest /ua2mdc/training message as {label: value}."""
    if not messages:
        return {}
    return dict(zip([d.label for d in messages[-1].layout.dim], messages[-1].data))


def status_of(messages, name, hardware_id=None):
    """Return the newest /diagnostics status called `name` (of that node namespace, when given)."""
    for msg in reversed(messages):
        for status in msg.status:
            if status.name == name and hardware_id in (None, status.hardware_id):
                return status
    return None


def level_of(status) -> int:
    return int.from_bytes(status.level, 'little') if isinstance(status.level, bytes) \
        else int(status.level)


def end_events(messages):
    return [e for e in (json.loads(m.data) for m in messages) if e['event'] == 'end']


@pytest.mark.slow
def test_an_unpaced_flood_of_transitions_is_stored_whole(processes, ros_domain):
    """
    An unpaced flood of transitions is stored in full.

    4,000 transitions at 500 per second (an unpaced lock-step lander's pace), far faster
    than the learner's updates: every one is stored, and the trainer says none were lost.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy
    from ua2mdc_ros.wire.interface import encode_transition
    node = ros_domain
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)
    processes.start('trainer_node', '-p', "checkpoint_dir:=''", '-p', 'buffer_size:=10000')
    qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
    publisher = node.create_publisher(Float32MultiArray, '/lander/transition', qos)
    assert spin_until(node, lambda: publisher.get_subscription_count() > 0, 60)
    rng = np.random.default_rng(0)
    count, RATE_HZ = 4000, float(os.environ.get('FLOOD_HZ', 500))
    started = time.monotonic()
    for seq in range(count):
        obs = rng.normal(size=8).astype(np.float32)
        publisher.publish(to_float32_multiarray(*encode_transition(
            obs, rng.uniform(-1, 1, 2), -1.0, obs, False, False, seq=seq)))
        while time.monotonic() < started + seq / RATE_HZ:
            rclpy.spin_once(node, timeout_sec=0)

    def all_stored():   # handed over by the node, then stored by its learner process
        stats = training_stats(training)
        return stats.get('/lander/stored') == count and stats.get('transitions') == count
    assert spin_until(node, all_stored, 60), training_stats(training)
    stats = training_stats(training)
    assert stats['/lander/received'] == count and stats['/lander/lost'] == 0
    assert stats['/lander/refused'] == 0
    # the learner is far behind: its debt is reported, capped and counted, never hidden
    assert stats['updates_owed'] + stats['updates'] + stats['updates_forgone'] >= \
        count - 128 - 1
    node.destroy_publisher(publisher)
    node.destroy_subscription(s1)


def stand_in_trainer(node):
    """Return a publisher on /lander/learned: the test's node now counts as a trainer."""
    from std_msgs.msg import UInt64
    return node.create_publisher(UInt64, '/lander/learned',
                                 QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))


def report_learned_until_seq_0_to_4_heard(node, processes, learned, transitions):
    """Report on `learned` until 5 transitions arrive; the bridge must have begun at seq 0."""
    from std_msgs.msg import UInt64
    from ua2mdc_ros.wire.interface import decode_transition

    def learned_so_far():   # this node learns from nothing: it only reports
        learned.publish(UInt64(data=0))
        return len(transitions) >= 5
    assert spin_until(node, learned_so_far, 60), processes.log('sim_bridge')
    assert [decode_transition(*from_multiarray(m)).seq for m in transitions[:5]] == \
        [0, 1, 2, 3, 4]


def bridge_waiting_statuses(messages) -> int:
    """Count the bridge's /diagnostics statuses that say it has not begun."""
    return sum(status.name == 'ua2mdc: sim_bridge' and status.message.startswith('waiting')
               for msg in messages for status in msg.status)


@pytest.mark.slow
def test_a_paced_bridge_waits_until_the_trainer_on_the_graph_listens(processes, ros_domain):
    """
    A node that publishes <vehicle>/learned is a trainer.

    The bridge sends nothing until that node also subscribes to <vehicle>/transition and
    reports on learned, as a trainer does once its reader has matched the bridge's writer (what
    it sent before would be lost to discovery), so the first transition it hears is seq 0.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_domain   # this test's node plays the trainer
    learned = stand_in_trainer(node)
    observations, s1 = collect(node, '/lander/observation', Float32MultiArray)
    diagnostics, s3 = collect(node, '/diagnostics', DiagnosticArray)
    # the bridge first, and the policy only once the bridge and this node have matched: a
    # bridge that has not yet discovered the trainer when the policy appears cannot wait for it
    processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0')
    assert spin_until(node, lambda: s1.get_publisher_count() > 0, 60), processes.log('sim_bridge')
    processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW, '-p', 'algorithm:=td3',
                    '-p',
                    'checkpoint:=none')
    assert spin_until(node, lambda: node.count_publishers('/lander/command') > 0 and
                      node.count_publishers('/lander/observation') > 0, 60)
    # the policy listens and speaks, the trainer does not listen yet: the bridge says it waits
    assert spin_until(node, lambda: 'waiting for the trainer' in processes.log('sim_bridge'),
                      30), processes.log('sim_bridge')
    assert observations == [], processes.log('sim_bridge')
    transitions, s2 = collect(node, '/lander/transition', Float32MultiArray)
    assert spin_until(node, lambda: s2.get_publisher_count() > 0, 60)
    # listening, matched, not yet reporting: still nothing, in two statuses the bridge sends
    # after the match (1 Hz), each of a bridge still waiting
    seen = len(diagnostics)
    assert spin_until(node, lambda: bridge_waiting_statuses(diagnostics[seen:]) >= 2, 30)
    assert transitions == [], processes.log('sim_bridge')
    report_learned_until_seq_0_to_4_heard(node, processes, learned, transitions)
    for entity in (s1, s2, s3):
        node.destroy_subscription(entity)
    node.destroy_publisher(learned)


def test_a_bridge_told_to_wait_for_a_trainer_waits_for_one_yet_to_come(processes, ros_domain):
    """
    With wait_for_trainer, no trainer on the graph is no reason to begin.

    Without it a paced bridge that sees no trainer begins after a second (the demo has none);
    with it, it begins only once a trainer listens and reports, and that trainer hears seq 0.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_domain   # this test's node plays the trainer, late
    observations, s1 = collect(node, '/lander/observation', Float32MultiArray)
    diagnostics, s3 = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('sim_bridge', '-p', 'command_timeout_s:=5.0', '-p', 'wait_for_trainer:=true')
    processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW, '-p', 'algorithm:=td3',
                    '-p',
                    'checkpoint:=none')
    assert spin_until(node, lambda: node.count_publishers('/lander/command') > 0 and
                      s1.get_publisher_count() > 0, 60)
    assert spin_until(node, lambda: 'waiting for the trainer (none named on the graph yet)' in
                      processes.log('sim_bridge'), 30), processes.log('sim_bridge')
    # three statuses (1 Hz) of a bridge still waiting: three times its discovery settling
    seen = len(diagnostics)
    assert spin_until(node, lambda: bridge_waiting_statuses(diagnostics[seen:]) >= 3, 30)
    assert observations == [], processes.log('sim_bridge')
    learned = stand_in_trainer(node)
    transitions, s2 = collect(node, '/lander/transition', Float32MultiArray)
    report_learned_until_seq_0_to_4_heard(node, processes, learned, transitions)
    for entity in (s1, s2, s3):
        node.destroy_subscription(entity)
    node.destroy_publisher(learned)


@pytest.mark.slow
def test_two_paced_vehicles_share_one_trainer_and_lose_nothing(processes, ros_domain):
    node = ros_domain
    vehicles = ('/lander_a', '/lander_b')
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)
    diagnostics, s2 = collect(node, '/diagnostics', DiagnosticArray)
    events = {v: collect(node, f'{v}/episode', String) for v in vehicles}
    shared, s3 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', "checkpoint_dir:=''",
                    '-p', 'publish_every_updates:=100', '-p', 'buffer_size:=20000',
                    '-p', f'vehicle_namespaces:=[{", ".join(vehicles)}]')
    # the vehicles start once the trainer listens: what it never heard is not its to count
    assert spin_until(node, lambda: bool(training), 60), processes.log('trainer_node')
    bridges = []
    for index, vehicle in enumerate(vehicles):
        name = vehicle.strip('/')
        processes.start('policy_node', '-r', f'__ns:={vehicle}', '-p', 'mode:=explore',
                        *FOLLOW,
                        '-p', 'algorithm:=td3', '-p', 'checkpoint:=none',
                        '-p', f'seed:={index}', name=f'policy_{name}')
        bridges.append(processes.start('sim_bridge', '-r', f'__ns:={vehicle}', '-p',
                                       'episodes:=4', '-p', f'seed:={index}', '-p',
                                       'command_timeout_s:=5.0', '-p', 'wait_for_trainer:=true',
                                       name=f'bridge_{name}'))
    assert spin_until(node, lambda: all(b.poll() is not None for b in bridges), 240), \
        processes.log('trainer_node')

    def episodes_heard():   # this probe may still be working through its backlog of messages
        return [[e['episode'] for e in end_events(events[v][0])] for v in vehicles]
    assert spin_until(node, lambda: episodes_heard() == [[1, 2, 3, 4]] * 2, 30), \
        '\n'.join([str(episodes_heard()),   # the bridges' logs are read only on a failure
                   *(processes.log(f'bridge_{v.strip("/")}') for v in vehicles)])
    steps = {v: sum(e['steps'] for e in end_events(events[v][0])) for v in vehicles}

    def all_stored():
        stats = training_stats(training)
        return all(stats.get(f'{v}/stored') == steps[v] for v in vehicles)
    assert spin_until(node, all_stored, 30), \
        f'{steps} {training_stats(training)}\n' + '\n'.join(
            processes.log(n) for n in ('trainer_node', 'bridge_lander_a', 'bridge_lander_b'))
    stats = training_stats(training)
    for vehicle in vehicles:
        # every transition sent arrived (seq complete), none refused, and its outcomes are
        # its own
        assert stats[f'{vehicle}/received'] == steps[vehicle]
        assert stats[f'{vehicle}/lost'] == 0 and stats[f'{vehicle}/refused'] == 0
        assert stats[f'{vehicle}/unheard'] == 0   # nothing sent before the two had matched
        assert stats[f'{vehicle}/episodes_missed'] == 0
        assert stats[f'{vehicle}/episodes_recent'] == 4
        assert 'trainer silent' not in processes.log(f'bridge_{vehicle.strip("/")}')
    assert stats['updates_forgone'] == 0
    # paced: learning kept up with both (each waits while more than 4 await their updates;
    # the holds themselves are test_stepping's). The learner process reports its updates a
    # report behind the stored count, so this waits for them: none was forgone (above), so
    # they arrive
    wanted = sum(steps.values()) - 128 - 2 * 5
    assert spin_until(node, lambda: training_stats(training)['updates'] >= wanted, 30), \
        (wanted, training_stats(training))

    def policy_versions():
        found = [status_of(diagnostics, 'ua2mdc: policy_node', v) for v in vehicles]
        return [None if s is None else {kv.key: kv.value for kv in s.values}['weights_version']
                for s in found]
    final = training_stats(training)['weights_version']
    assert spin_until(node, lambda: policy_versions() == [str(int(final))] * 2, 30), \
        (policy_versions(), final)
    # the shared uncertainty topic names each message's vehicle
    from ua2mdc_ros.wire.interface import vehicle_of
    assert {vehicle_of(from_multiarray(m)[0]) for m in shared} == set(vehicles)
    for sub in (s1, s2, s3, *(sub for _, sub in events.values())):
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_the_point_mass_learns_through_the_unchanged_nodes(processes, ros_domain):
    """
    A vehicle of other sizes trains through the same nodes.

    A vehicle with 5 observations and 2 actions in [-2, 2] x [-1, 3] (integers on the
    command line) trains through the same nodes: returns rise far above a random policy.
    """
    from sim_bridge.point_mass import PointMass
    node = ros_domain
    env, random_returns = PointMass(), []
    for episode in range(20):
        env.reset(seed=10_000 + episode)
        env.action_space.seed(episode)
        info = {}
        while 'outcome' not in info:
            info = env.step(env.action_space.sample())[4]
        random_returns.append(info['episode_return'])
    sizes = ('-p', 'observation_size:=5', '-p', 'action_low:=[-2, -1]', '-p',
             'action_high:=[2, 3]')
    events, s1 = collect(node, '/point_mass/episode', String)
    training, s2 = collect(node, '/ua2mdc/training', Float32MultiArray)
    processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', "checkpoint_dir:=''",
                    '-p', 'publish_every_updates:=100', '-p', 'vehicle_namespaces:=[/point_mass]',
                    *sizes)
    assert spin_until(node, lambda: bool(training), 60), processes.log('trainer_node')
    processes.start('policy_node', '-r', '__ns:=/point_mass', '-p', 'mode:=explore',
                    *FOLLOW, '-p',
                    'algorithm:=td3', '-p', 'checkpoint:=none', *sizes)
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p',
                             'vehicle:=point_mass', '-p', 'episodes:=90', '-p',
                             'command_timeout_s:=5.0')
    assert spin_until(node, lambda: bridge.poll() is not None, 400), \
        processes.log('sim_bridge')
    returns = [e['return'] for e in end_events(events)]
    # the probe may miss the first episodes while discovering; 90 episodes, because one run in
    # about 15 of 60 episodes was still learning at the end (median of its last 10: -156)
    assert len(returns) >= 80
    first, last, chance = (float(np.median(r))
                           for r in (returns[:10], returns[-10:], random_returns))
    assert last > first and last > 0.5 * chance, (
        f'first {first:.0f} last {last:.0f} chance {chance:.0f}\n'
        f'returns {[round(r) for r in returns]}\n{training_stats(training)}\n'
        + processes.log('policy_node'))
    for sub in (s1, s2):
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_a_vehicle_of_other_sizes_is_refused_with_one_clear_error(processes, ros_domain):
    """
    A point mass (5 observations) beside a lander trainer (8).

    The trainer refuses its transitions with one ERROR, not one per message, and its policy, which
    refuses the trainer's untrained weights, says that it waits for trained ones.
    """
    node = ros_domain
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', "checkpoint_dir:=''",
                    '-p', 'vehicle_namespaces:=[/point_mass]', '-p',
                    'publish_every_updates:=50')
    processes.start('policy_node', '-r', '__ns:=/point_mass', '-p', 'mode:=explore',
                    *FOLLOW, '-p',
                    'algorithm:=td3', '-p', 'checkpoint:=none', '-p', 'observation_size:=5',
                    '-p', 'action_low:=[-2.0, -1.0]', '-p', 'action_high:=[2.0, 3.0]')
    bridge = processes.start('sim_bridge', '-r', '__ns:=/point_mass', '-p',
                             'vehicle:=point_mass', '-p', 'episodes:=40', '-p',
                             'command_timeout_s:=5.0')

    def levels():
        trainer = status_of(diagnostics, 'ua2mdc: trainer_node /point_mass')
        policy = status_of(diagnostics, 'ua2mdc: policy_node', '/point_mass')
        return trainer, policy

    def both_say_so():   # while the vehicle flies
        trainer, policy = levels()
        return None not in (trainer, policy) and '5 observations' in trainer.message and \
            'untrained' in policy.message
    assert spin_until(node, both_say_so, 60), [getattr(x, 'message', None) for x in levels()]
    trainer, policy = levels()
    # its start event declares the other sizes (or a transition shows them, if it comes first)
    assert level_of(trainer) == 2 and re.search('(declares|sends) 5 observations',
                                                trainer.message)

    def counts():
        return {kv.key: kv.value for kv in levels()[0].values}
    # every transition refused, and every start event that declared the other sizes (when a
    # transition was refused first, its start event may have gone before the trainer matched
    # it: the next one is then the first counted)
    assert spin_until(node, lambda: float(counts()['events_refused']) >= 1, 60), counts()
    assert counts()['stored'] == '0'
    # the policy waits for trained weights (issue 44.9: no ERROR of its own at a training
    # start); the trainer's ERROR above is what tells the operator to act
    assert level_of(policy) < 2 and 'untrained' in policy.message
    assert processes.log('trainer_node').count('5 observations and 2 actions') == 1
    assert spin_until(node, lambda: bridge.poll() is not None, 120), processes.log('sim_bridge')
    assert processes.log('trainer_node').count('5 observations and 2 actions') == 1
    assert 'trainer silent' not in processes.log('sim_bridge')   # refusals release pacing
    # and its last episode: the trainer says it may stop (no validation of a refused vehicle)
    assert 'no word from the trainer' not in processes.log('sim_bridge')
    node.destroy_subscription(s1)


@pytest.mark.slow
def test_the_minimal_vehicle_of_the_guide_trains_with_the_nodes(processes, ros_domain):
    node = ros_domain
    example = Path(__file__).resolve().parents[1] / 'examples' / 'minimal_vehicle.py'
    sizes = ('-p', 'observation_size:=2', '-p', 'action_low:=[-2]', '-p', 'action_high:=[2]')
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)
    commands, s2 = collect(node, '/cart/command', Float32MultiArray)
    processes.start('trainer_node', '-p', 'algorithm:=td3', '-p', "checkpoint_dir:=''",
                    '-p', 'vehicle_namespaces:=[/cart]', '-p', 'validate_every:=3', '-p',
                    'validation_episodes:=2', *sizes)
    assert spin_until(node, lambda: bool(training), 60), processes.log('trainer_node')
    processes.start('policy_node', '-r', '__ns:=/cart', '-p', 'mode:=explore', *FOLLOW, '-p',
                    'algorithm:=td3', '-p', 'checkpoint:=none', *sizes)
    vehicle = processes.start('', '-r', '__ns:=/cart', '-p', 'episodes:=6', '-p',
                              'wait_for_trainer:=true', name='cart',
                              command=[sys.executable, str(example)])
    assert spin_until(node, lambda: vehicle.poll() is not None, 120), processes.log('cart')
    assert vehicle.returncode == 0, processes.log('cart')
    assert 'episode 6: return' in processes.log('cart')     # it says what it flew
    # held, it said so: its policy stood by, never taking it for lost
    assert 'fallback command published' not in processes.log('policy_node')
    # it flew the validation asked after episode 3 (and stored none of its steps)
    assert spin_until(node, lambda: 'validation after training episode 3' in
                      processes.log('trainer_node'), 20), processes.log('trainer_node')
    assert 'validation 1 flown in' in processes.log('trainer_node')   # and how fast
    assert spin_until(node, lambda: training_stats(training).get('/cart/stored') == 300, 20), \
        training_stats(training)
    stats = training_stats(training)
    assert stats['/cart/lost'] == 0 and stats['/cart/refused'] == 0
    assert stats['/cart/episodes_recent'] == 6
    values = np.concatenate([np.asarray(m.data) for m in commands])
    assert values.size >= 100 and np.all(np.abs(values) <= 2.0)
    for sub in (s1, s2):
        node.destroy_subscription(sub)


def test_a_policy_flies_its_checkpoints_alpha_unless_the_operator_sets_one(processes,
                                                                           ros_domain):
    """policy_node's decision settings default to the checkpoint's, as evaluate's do."""
    from policies import make_agent, save_checkpoint
    from policies.config import UA2MDCConfig
    node = ros_domain
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1],
                       UA2MDCConfig(hidden_sizes=(16,), num_quantiles=4, cvar_alpha=0.5,
                                    num_candidates=3))
    path = processes.tmp_path / 'alpha_half.pt'
    save_checkpoint(path, agent, {'weights_version': 1})
    observation = to_float32_multiarray(*encode_segments([('observation', np.zeros(8))]))
    publisher = node.create_publisher(Float32MultiArray, '/lander/observation',
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    alphas = {}
    for name, extra in (('checkpoint', ()), ('operator', ('-p', 'alpha:=0.1'))):
        received, sub = collect(node, '/lander/uncertainty', Float32MultiArray)
        policy = processes.start('policy_node', '-p', f'checkpoint:={path}', *extra,
                                 name=f'policy_{name}')

        def answered():
            publisher.publish(observation)
            return bool(received)
        assert spin_until(node, answered, 60), processes.log(f'policy_{name}')
        values = decode_segments(*from_multiarray(received[-1]), UNCERTAINTY_LABELS)
        alphas[name] = float(values['alpha'][0])
        policy.send_signal(2)
        policy.wait(10)
        node.destroy_subscription(sub)
    node.destroy_publisher(publisher)
    assert alphas == {'checkpoint': 0.5, 'operator': pytest.approx(0.1)}


READER = """
import sys, rclpy
from std_msgs.msg import String
from ua2mdc_ros.ros.node_helpers import EVENT_QOS
rclpy.init(args=sys.argv)
node = rclpy.create_node('delivery_reader')
node.create_subscription(String, '/delivery_check', lambda m: print(m.data, flush=True), EVENT_QOS)
rclpy.spin(node)
"""


def test_a_stopping_node_waits_for_its_readers_to_acknowledge(processes, ros_domain):
    """
    wait_until_delivered reports a reader that has not acknowledged, then one that has.

    The reader is a separate process, frozen with SIGSTOP: it cannot acknowledge until resumed.
    """
    from ua2mdc_ros.ros.node_helpers import EVENT_QOS, wait_until_delivered
    node = ros_domain
    publisher = node.create_publisher(String, '/delivery_check', EVENT_QOS)
    reader = processes.start('', command=[sys.executable, '-c', READER], name='reader')
    assert spin_until(node, lambda: publisher.get_subscription_count() == 1, 30)
    try:
        reader.send_signal(signal.SIGSTOP)
        publisher.publish(String(data='last words'))
        assert wait_until_delivered(node, 1.0) == 1
        reader.send_signal(signal.SIGCONT)
        assert wait_until_delivered(node, 10.0) == 0
    finally:
        reader.send_signal(signal.SIGCONT)
        node.destroy_publisher(publisher)
    assert spin_until(node, lambda: 'last words' in processes.log('reader'), 10)


def signed_weights_from_the_domain_key(updates: int, run: int):
    """Return genuinely signed weights (the nodes' own key, ROS_HOME), as any trainer signs."""
    from policies.files.checkpoint import make_agent
    from ua2mdc_ros.ros.ros_messages import to_uint8_multiarray
    from ua2mdc_ros.runtime.learner import Learner
    from ua2mdc_ros.wire.weights_auth import load_or_create_key
    agent = make_agent('ua2mdc', 8, [-1, -1], [1, 1])
    agent.num_updates = updates
    trainer = Learner(agent)
    trainer.run = run
    return to_uint8_multiarray(*trainer.export_weights(load_or_create_key()[0]))


@pytest.mark.slow
def test_a_deployed_policy_flies_only_what_its_operator_chose(processes, ros_domain):
    """
    Issue 30.1-3: no trainer, replay or peer changes what a deployed vehicle flies.

    A deployed policy beside an untrained trainer and a peer replaying genuinely signed weights
    keeps its checkpoint; a peer's use_sim_time is refused by every node; a long-integer episode
    event never silences the trainer's telemetry.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy
    from std_msgs.msg import UInt8MultiArray
    node = ros_domain
    uncertainty, s1 = collect(node, '/ua2mdc/uncertainty', Float32MultiArray)
    diagnostics, s2 = collect(node, '/diagnostics', DiagnosticArray)
    training, s3 = collect(node, '/ua2mdc/training', Float32MultiArray)
    processes.start('policy_node', *SINGLE)                          # deploy, a shipped policy
    processes.start('trainer_node', '-p', 'checkpoint_dir:=none',    # untrained, same key
                    '-p', 'publish_every_updates:=1')
    bridge = processes.start('sim_bridge', '-p', 'episodes:=0')
    assert spin_until(node, lambda: len(uncertainty) > 20, 90), processes.log('policy_node')
    replayer = node.create_publisher(UInt8MultiArray, '/ua2mdc/weights', QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    # a deployed policy does not even listen for weights: what it flies over the next 100
    # decisions is the test (a policy that listened would get the latched "better" one)
    for updates in (1, 10**9):   # a captured early message, and a "better" one
        replayer.publish(signed_weights_from_the_domain_key(updates, run=2**62))
    before = len(uncertainty)
    assert spin_until(node, lambda: len(uncertainty) > before + 100, 60)
    versions = {decode_segments(*from_multiarray(m), UNCERTAINTY_LABELS)['weights_version'][0]
                for m in uncertainty}
    assert versions == {0.0}, versions                 # the shipped checkpoint throughout
    log = processes.log('policy_node')
    assert 'adopted' not in log and 'flies this checkpoint only' in log
    # gone with its latched replay, which a later test's following policy would adopt
    node.destroy_publisher(replayer)

    for service in ('/lander/policy_node', '/lander/sim_bridge', '/trainer_node'):
        result = set_parameter(node, f'{service}/set_parameters', 'use_sim_time', True)
        assert not result.successful and 'read-only after start' in result.reason, service
    result = set_parameter(node, '/lander/policy_node/set_parameters', 'alpha', 0.5)
    assert result.successful                          # a run-time parameter, logged with both
    changed = f'parameter alpha: {single_alpha()!r} -> 0.5'
    assert spin_until(node, lambda: changed in processes.log('policy_node'), 10), \
        processes.log('policy_node')

    events = node.create_publisher(String, '/lander/episode', QoSProfile(
        depth=100, reliability=ReliabilityPolicy.RELIABLE))
    spin_until(node, lambda: events.get_subscription_count() > 0, 20)
    events.publish(String(data='{"event": "end", "episode": 1' + '0' * 400 + '}'))

    def event_refused():
        lander = diagnostics_values(diagnostics, 'ua2mdc: trainer_node /lander')
        return int(float(lander.get('events_refused', 0))) >= 1
    assert spin_until(node, event_refused, 20), processes.log('trainer_node')
    heard = len(training)
    assert spin_until(node, lambda: len(training) >= heard + 3, 20), processes.log('trainer_node')
    trainer_status = diagnostics_values(diagnostics, 'ua2mdc: trainer_node')
    assert int(float(trainer_status['parameter_changes_refused'])) == 1
    assert 'callback failed' not in processes.log('trainer_node')
    assert bridge.poll() is None
    # checkpoint_dir:=none keeps no files at all (the "" of a parameter file cannot be given
    # with -p)
    assert not any((processes.tmp_path / name).exists() for name in
                   ('none', 'trainer_checkpoints'))
    for sub in (s1, s2, s3):
        node.destroy_subscription(sub)


@pytest.mark.slow
def test_a_held_paced_vehicle_gets_no_fallback_but_a_lost_one_does(processes, ros_domain):
    """
    Issue 30.4: pacing holds the vehicle (trainer stopped for 3 s): the policy stands by.

    Then the vehicle dies: the policy falls back within its input timeout.
    """
    node = ros_domain
    trainer = processes.start('trainer_node', '-p', 'checkpoint_dir:=none')
    # an input timeout of 2 s, twice the default: on two busy cores (a learner process on one)
    # a bridge has been stalled for a second between its 0.1 s hold announcements
    processes.start('policy_node', '-p', 'mode:=explore', '-p', 'input_timeout_s:=2.0', *FOLLOW)
    bridge = processes.start('sim_bridge', '-p', 'wait_for_trainer:=true', '-p',
                             'command_timeout_s:=5.0')
    transitions, s1 = collect(node, '/lander/transition', Float32MultiArray)
    events, s2 = collect(node, '/lander/episode', String)
    assert spin_until(node, lambda: len(transitions) > 100, 120), processes.log('sim_bridge')

    def fallbacks():
        return processes.log('policy_node').count('fallback command published')

    def held_for(seconds):     # the bridge announces how long it has held, every 0.1 s
        return any(e.get('event') == 'hold' and e['held_s'] >= seconds
                   for e in (json.loads(m.data) for m in events))
    before = fallbacks()   # the hold is what is tested: count from here
    trainer.send_signal(signal.SIGSTOP)         # the trainer node is away: the bridge holds
    try:
        assert spin_until(node, lambda: held_for(3.0), 30), processes.log('sim_bridge')
        held = len(transitions)
        assert spin_until(node, lambda: held_for(4.0), 10), processes.log('sim_bridge')
        assert len(transitions) <= held + 5     # it really was held
    finally:
        trainer.send_signal(signal.SIGCONT)
    assert spin_until(node, lambda: len(transitions) > held + 50, 60)
    assert fallbacks() == before, processes.log('policy_node')[-3000:]
    bridge.kill()                               # a real loss
    assert spin_until(node, lambda: fallbacks() > before, 10), processes.log('policy_node')
    for sub in (s1, s2):
        node.destroy_subscription(sub)


def test_the_end_of_a_demo_is_no_error(processes, ros_domain):
    """A bridge that has flown its episodes says so: the policy stands by, with no ERROR."""
    from diagnostic_msgs.msg import DiagnosticArray
    node = ros_domain
    diagnostics, sub = collect(node, '/diagnostics', DiagnosticArray)
    processes.start('policy_node', '-p', 'input_timeout_s:=0.5')
    bridge = processes.start('sim_bridge', '-p', 'episodes:=1')
    assert spin_until(node, lambda: bridge.poll() is not None, 120), processes.log('sim_bridge')
    assert spin_until(node, lambda: 'the vehicle has finished' in
                      processes.log('policy_node'), 10), processes.log('policy_node')
    # its status says so, twice (1 Hz), beyond its 0.5 s input timeout: standing by, not lost
    seen = len(diagnostics)

    def standing_by():
        return [status.level for msg in diagnostics[seen:] for status in msg.status
                if status.name == 'ua2mdc: policy_node'
                and status.message.startswith('the vehicle has finished')]
    assert spin_until(node, lambda: len(standing_by()) >= 2, 10), processes.log('policy_node')
    assert all(level in (b'\x00', 0) for level in standing_by())        # OK
    assert 'ERROR' not in processes.log('policy_node')
    node.destroy_subscription(sub)


@pytest.mark.slow
def test_a_monitor_and_recorder_waiting_for_more_landings_stop_with_the_vehicle(
        processes, ros_domain):
    """
    A monitor or recorder waiting for a landing that never comes ends when the vehicle stops.

    Told to wait for 3 landings of a vehicle that flies 2 (as one that missed a landing would
    be), both end at the vehicle's `stop` event, say how many they saw, and exit 0: a demo
    cannot hang on a landing its monitor missed (the CI run that hung, issue 44.10).
    """
    node = ros_domain
    monitor = processes.start('monitor', '-p', 'episodes:=3')
    recorder = processes.start('recorder', '-p', 'episodes:=3', '-p', 'output:=flight.mcap')
    processes.start('policy_node', '-p', 'input_timeout_s:=60.0')
    # all three listen on episode before the vehicle starts (as a monitor started before it)
    assert spin_until(node, lambda: node.count_subscribers('/lander/episode') >= 3, 60)
    bridge = processes.start('sim_bridge', '-p', 'episodes:=2')
    assert spin_until(node, lambda: bridge.poll() is not None, 120), processes.log('sim_bridge')
    assert spin_until(node, lambda: monitor.poll() is not None and recorder.poll() is not None,
                      60), processes.log('monitor') + processes.log('recorder')
    assert monitor.returncode == 0 and recorder.returncode == 0
    # how many each saw is discovery's business (on a loaded machine a new participant can take
    # seconds to find another, and the bridge cannot wait for a reader it has not discovered):
    # each says it, and its summary is of what it saw
    seen = re.search(r'saw (\d) of the 3 landings', processes.log('monitor'))
    assert seen and 1 <= int(seen.group(1)) <= 2, processes.log('monitor')
    assert f'summary of {seen.group(1)} landings' in processes.log('monitor')
    recorded = re.search(r'after (\d) of the 3 landings', processes.log('recorder'))
    assert recorded and int(recorded.group(1)) <= 2, processes.log('recorder')
    assert (processes.tmp_path / 'flight.mcap').stat().st_size > 10_000


def test_a_policy_takes_its_sizes_from_its_checkpoint(processes, ros_domain):
    """Issue 30.9: a policy for 5 observations needs no size parameters for a 5-value vehicle."""
    from policies.files.checkpoint import make_agent, save_checkpoint
    node = ros_domain
    save_checkpoint(processes.tmp_path / 'five.pt', make_agent('td3', 5, [-2, -1], [2, 3]))
    processes.start('policy_node', '-r', '__ns:=/five', '-p', 'checkpoint:=five.pt')
    commands, s1 = collect(node, '/five/command', Float32MultiArray)
    pub = node.create_publisher(Float32MultiArray, '/five/observation',
                                QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
    assert spin_until(node, lambda: pub.get_subscription_count() > 0, 60)
    for _ in range(50):
        pub.publish(to_float32_multiarray(*encode_segments([('observation', [0.1] * 5)])))
        if spin_until(node, lambda: commands, 0.5):
            break
    command = decode_segments(*from_multiarray(commands[-1]), ['command'])['command']
    assert len(command) == 2 and -2 <= command[0] <= 2 and -1 <= command[1] <= 3
    node.destroy_subscription(s1)


@pytest.mark.slow
@pytest.mark.parametrize('stop_signal', ['SIGINT', 'SIGTERM'])
def test_a_trainer_stopped_while_learning_writes_its_checkpoint_and_exits_0(
        processes, ros_domain, stop_signal):
    """Issue 31: the first signal stops every node with exit 0; the trainer saves first."""
    from policies.files.checkpoint import read_resume_state
    node = ros_domain
    trainer = processes.start('trainer_node', '-p', 'checkpoint_dir:=ckpt', '-p',
                              'buffer_size:=20000')
    policy = processes.start('policy_node', '-p', 'mode:=explore', *FOLLOW)
    bridge = processes.start('sim_bridge', '-p', 'wait_for_trainer:=true')
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)

    def updates():
        if not training:
            return 0
        return decode_segments(*from_multiarray(training[-1]), ['updates'])['updates'][0]
    assert spin_until(node, lambda: updates() > 50, 120), processes.log('trainer_node')
    for proc in (trainer, policy, bridge):
        proc.send_signal(getattr(signal, stop_signal))
    if stop_signal == 'SIGINT':          # a terminal's Ctrl-C and launch's SIGINT both arrive
        trainer.send_signal(signal.SIGINT)
    for proc, name in ((trainer, 'trainer_node'), (policy, 'policy_node'), (bridge, 'sim_bridge')):
        assert proc.wait(60) == 0, processes.log(name)
        assert 'Traceback' not in processes.log(name) and \
            'Failed to publish log message' not in processes.log(name), processes.log(name)
    log = processes.log('trainer_node')
    assert 'checkpoint written: ckpt' in log, log
    state = read_resume_state(processes.tmp_path / 'ckpt' / 'resume.pt')
    assert state['checkpoint']['updates'] >= 50
    node.destroy_subscription(s1)


def test_a_learner_that_dies_is_an_error_on_diagnostics_not_a_dead_trainer(processes,
                                                                           ros_domain):
    """Its learner process killed, the trainer node stays up, says so, and stops with exit 0."""
    node = ros_domain
    trainer = processes.start('trainer_node', '-p', 'checkpoint_dir:=ckpt')
    diagnostics, s1 = collect(node, '/diagnostics', DiagnosticArray)
    assert spin_until(node, lambda: diagnostics_values(diagnostics, 'ua2mdc: trainer_node'),
                      120), processes.log('trainer_node')
    # the learner (multiprocessing's resource tracker is a child too)
    children = subprocess.run(['pgrep', '-P', str(trainer.pid), '-f', 'spawn_main'],
                              capture_output=True, text=True).stdout.split()
    assert len(children) == 1, children
    os.kill(int(children[0]), signal.SIGKILL)

    def says_it_died():
        return any(status.name == 'ua2mdc: trainer_node' and status.level in (b'\x02', 2) and
                   'learner process ended' in status.message
                   for msg in diagnostics[-3:] for status in msg.status)
    assert spin_until(node, says_it_died, 60), processes.log('trainer_node')
    assert trainer.poll() is None
    trainer.send_signal(signal.SIGINT)
    assert trainer.wait(60) == 0
    log = processes.log('trainer_node')
    assert 'learner process died (exit code -9)' in log and 'final checkpoint not written' in log
    assert 'Traceback' not in log, log
    node.destroy_subscription(s1)


@pytest.mark.slow
def test_the_train_setup_stops_on_sigint_with_its_checkpoint_and_no_error(tmp_path, ros_domain):
    """`python -m ua2mdc_ros.ros.setups train`, Ctrl-C once training runs: as ros2 launch would."""
    executable_dir()
    node = ros_domain
    training, s1 = collect(node, '/ua2mdc/training', Float32MultiArray)
    runner = start_setup(['train', 'episodes:=0'], tmp_path)
    try:
        assert spin_until(node, lambda: len(training) >= 3, 120)
    finally:
        runner.send_signal(signal.SIGINT)
        output = finish_setup(runner, timeout=60)
    assert runner.returncode == 0, output[-3000:]
    assert (tmp_path / 'trainer_checkpoints' / 'resume.pt').exists(), output[-3000:]
    for noise in ('[ERROR]', 'Traceback', 'still running', 'Failed to publish log message'):
        assert noise not in output, output[-3000:]
    node.destroy_subscription(s1)
