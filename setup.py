"""ament_python package definition of capsule_ros (works with colcon and with pip)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'capsule_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/foxglove', glob('foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='capsule_ros maintainers',
    maintainer_email='capsule-ros@example.com',
    description='Vibro-impact capsule robot in the intestine: simulator, coil driver, MCAP recorder, analysis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'capsule-ros = capsule_ros.cli:main',
            'simulator = capsule_ros.nodes.simulator:main',
            'coil_driver = capsule_ros.nodes.coil_driver:main',
            'recorder = capsule_ros.nodes.recorder:main',
            'replay = capsule_ros.nodes.replay:main',
            'fold_climber = capsule_ros.nodes.fold_climber:main',
        ],
        # the controller-testing fixtures (capsule_sim) for any pytest suite
        'pytest11': [
            'capsule_ros = capsule_ros.testing',
        ],
    },
)
