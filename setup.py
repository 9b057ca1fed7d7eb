# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""ament_python package ua2mdc_ros: nodes (ua2mdc_ros), simulator (sim_bridge), core (policies)."""

from glob import glob

from setuptools import setup

package_name = 'ua2mdc_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, 'policies', 'sim_bridge'],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/models', glob('models/*.pt') + glob('models/*.onnx')),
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
            'sim_bridge = ua2mdc_ros.sim_bridge_node:main',
            'policy_node = ua2mdc_ros.policy_node:main',
            'trainer_node = ua2mdc_ros.trainer_node:main',
            'monitor = ua2mdc_ros.monitor_node:main',
            'recorder = ua2mdc_ros.recorder_node:main',
            'train = ua2mdc_ros.train:main',
            'evaluate = ua2mdc_ros.evaluate:main',
            'export = ua2mdc_ros.export:main',
        ],
    },
)
