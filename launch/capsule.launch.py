"""ros2 launch capsule_ros capsule.launch.py [params_file:=...] [amplitude:=0.025] [record:=true output:=run.mcap]

For a real ROS 2 Jazzy install (launch_ros present).  Where ``ros2 launch`` is
missing (the PyPI wheels), use ``capsule-ros run`` / ``python -m capsule_ros.launcher``,
which starts the same three nodes with the same parameters.

Set ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a ``ROS_DOMAIN_ID`` in the
environment before launching; the nodes inherit them.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory('capsule_ros')
    default_params = os.path.join(share, 'config', 'default.yaml')
    params_file = LaunchConfiguration('params_file')
    record = LaunchConfiguration('record')
    args = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='ROS 2 parameters file of all nodes'),
        DeclareLaunchArgument('amplitude', default_value='0.0', description='coil driver P_d [N]'),
        DeclareLaunchArgument('frequency', default_value='20.0', description='coil driver 1/T [Hz]'),
        DeclareLaunchArgument('duty_cycle', default_value='0.5', description='coil driver D'),
        DeclareLaunchArgument('real_time_factor', default_value='1.0',
                              description='simulator real_time_factor (0 = as fast as possible)'),
        DeclareLaunchArgument('end_time', default_value='0.0',
                              description='simulator stops and exits at this sim time (0 = never)'),
        DeclareLaunchArgument('record', default_value='false', description='start capsule_recorder too'),
        DeclareLaunchArgument('output', default_value='', description='recorder output .mcap (empty: default name)'),
    ]
    def typed(name: str, kind: type) -> ParameterValue:
        return ParameterValue(LaunchConfiguration(name), value_type=kind)

    simulator = Node(
        package='capsule_ros', executable='simulator', name='capsule_simulator', output='screen',
        parameters=[params_file, {'real_time_factor': typed('real_time_factor', float),
                                  'end_time': typed('end_time', float),
                                  'wait_for_recorder': typed('record', bool)}])
    driver = Node(
        package='capsule_ros', executable='coil_driver', name='coil_driver', output='screen',
        parameters=[params_file, {'amplitude': typed('amplitude', float), 'frequency': typed('frequency', float),
                                  'duty_cycle': typed('duty_cycle', float)}])
    recorder = Node(
        package='capsule_ros', executable='recorder', name='capsule_recorder', output='screen',
        parameters=[params_file, {'output': typed('output', str)}],
        condition=IfCondition(record))
    return LaunchDescription(args + [recorder, simulator, driver])
