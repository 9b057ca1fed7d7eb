# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""ament_python package ua2mdc_ros: nodes (ua2mdc_ros), simulator (sim_bridge), core (policies)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'ua2mdc_ros'


def wheels_prefix_hooks():
    """
    Write the environment hook that puts the ROS 2 wheels' prefix on AMENT_PREFIX_PATH.

    Installed from PyPI wheels, the message packages (std_msgs, ...) live in this Python's own
    prefix, which install/setup.bash would otherwise leave out, so `ros2 interface show` could
    not find them. colcon.pkg names the hook; on a ROS install the prefix holds no ament index
    and the hook is empty.
    """
    import importlib.util
    spec = importlib.util.find_spec('std_msgs')   # the wheels put it in the Python's prefix
    prefix, found = '', False
    folder = os.path.dirname(spec.origin) if spec is not None and spec.origin else ''
    while folder and os.path.dirname(folder) != folder:
        folder = os.path.dirname(folder)
        if os.path.exists(os.path.join(folder, 'share', 'ament_index', 'resource_index',
                                       'packages', 'std_msgs')):
            prefix, found = folder, True
            break
    os.makedirs('hook', exist_ok=True)
    # the same forms as colcon's own hooks (package.sh defines _colcon_prepend_unique_value)
    with open(os.path.join('hook', 'ros_wheels_prefix.dsv'), 'w') as f:
        f.write(f'prepend-non-duplicate;AMENT_PREFIX_PATH;{prefix}\n' if found else '')
    with open(os.path.join('hook', 'ros_wheels_prefix.sh'), 'w') as f:
        f.write("# the ROS 2 wheels' prefix (written by setup.py)\n")
        if found:
            f.write(f'_colcon_prepend_unique_value AMENT_PREFIX_PATH "{prefix}"\n')
    return ['hook/ros_wheels_prefix.dsv', 'hook/ros_wheels_prefix.sh']


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=[package_name, f'{package_name}.*', 'policies',
                                    'policies.*', 'sim_bridge']),
    package_data={f'{package_name}.ros': ['fastdds_memory.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/models', glob('models/*.pt') + glob('models/*.onnx')),
        ('share/' + package_name + '/hook', wheels_prefix_hooks()),
    ],
    # no exact pins here: a ROS user's environment provides these; requirements.txt pins them
    install_requires=['setuptools', 'numpy', 'torch', 'gymnasium[box2d]'],
    zip_safe=True,
    maintainer='ua2mdc_ros maintainers',
    maintainer_email='maintainers@ua2mdc-ros.org',
    description='UA2-MDC risk-aware RL controller for ROS 2 vehicles, with a windy Lunar Lander',
    license='Apache-2.0',
    extras_require={'test': ['pytest'], 'onnx': ['onnx', 'onnxruntime']},
    entry_points={
        'console_scripts': [
            'sim_bridge = ua2mdc_ros.nodes.sim_bridge_node:main',
            'policy_node = ua2mdc_ros.nodes.policy_node:main',
            'trainer_node = ua2mdc_ros.nodes.trainer_node:main',
            'monitor = ua2mdc_ros.nodes.monitor_node:main',
            'recorder = ua2mdc_ros.nodes.recorder_node:main',
            'train = ua2mdc_ros.tools.train:main',
            'evaluate = ua2mdc_ros.tools.evaluate:main',
            'export = ua2mdc_ros.tools.export_onnx:main',
            'make_crowd = ua2mdc_ros.tools.make_crowd:main',
            'choose_policy = ua2mdc_ros.tools.choose_policy:main',
            'calibrate_shield = ua2mdc_ros.tools.calibrate_shield:main',
            'show_landings = ua2mdc_ros.logs.recording:main',
            'make_weights_key = ua2mdc_ros.wire.weights_auth:main',
        ],
    },
)
