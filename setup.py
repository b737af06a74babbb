"""ament_python package definition of capsule_ros (works with colcon and with pip)."""
import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'capsule_ros'
#: the node executables (``ros2 run capsule_ros <name>``), see capsule_ros/sim/contract.py EXECUTABLES
NODES = ('simulator', 'coil_driver', 'recorder', 'replay', 'fold_climber')
#: pip ignores setup.cfg's install_scripts, so a wheel (pip install ., scripts/setup) also carries
#: <prefix>/lib/capsule_ros/<name>, where ros2 run and launch_ros look; colcon's setup.py install
#: honours setup.cfg and puts the console scripts there itself
WHEEL = any(cmd in sys.argv for cmd in ('bdist_wheel', 'editable_wheel'))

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
    ] + ([('lib/' + PACKAGE, ['libexec/' + name for name in NODES])] if WHEEL else []),
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='capsule_ros maintainers',
    maintainer_email='capsule-ros@example.com',
    description='Vibro-impact capsule robot in the intestine: simulator, coil driver, MCAP recorder, analysis.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'capsule-ros = capsule_ros.cli:main',
        ] + [f'{name} = capsule_ros.nodes.{name}:main' for name in NODES],
        # the controller-testing fixtures (capsule_sim) for any pytest suite
        'pytest11': [
            'capsule_ros = capsule_ros.testing',
        ],
    },
)
