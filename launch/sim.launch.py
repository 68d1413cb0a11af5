# SPDX-License-Identifier: Apache-2.0
r"""The simulated bench: plant_sim and funnel_controller, armed at start.

    ros2 launch exca_funnel_control sim.launch.py
    ros2 launch exca_funnel_control sim.launch.py controller:=PID \
        scenario_file:=scenarios/step.yaml realtime_factor:=2.0 rviz:=true

The wiring of ``exca_eval demo`` (exca_funnel_control/evaluation/demo.py): the plant owns time
(``publish_clock``: /clock at ``realtime_factor`` x real time) and the controller runs
on it (``use_sim_time``); both read their shipped parameter files, with the overrides
below on top. The controller has ``autostart`` true, so it configures and activates
itself and holds the plant's first position; send a trajectory to
``/funnel_controller/joint_trajectory``. Unlike the demo, the plant is the one of
config/plant_sim.yaml (no ``deviation`` from the controller's model) and no trajectory
is sent. ``rviz:=true`` adds robot_state_publisher and RViz (rviz/excavator.rviz).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import FileContent, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'exca_funnel_control'

#: s: the controller's stale_timeout in the demo (evaluation/demo.py DEFAULT_STALE_TIMEOUT_S): on a
#: loaded 2-core machine the other process may hold the CPU longer than the shipped
#: 50 ms, a correct fail-safe but not what a simulation is for.
SIM_STALE_TIMEOUT_S = '0.2'
#: s: the plant's own command_timeout (config/plant_sim.yaml), scaled with the clock.
PLANT_COMMAND_TIMEOUT_S = 0.1
#: s: upper bound of the scaled timeouts, as in the demo.
MAX_SCALED_TIMEOUT_S = 10.0


def _nodes(context, *args, **kwargs):
    """Build the two nodes from the evaluated launch arguments."""
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    factor = float(arg('realtime_factor'))
    if not factor > 0.0:
        raise ValueError(f'realtime_factor = {factor}: must be > 0')
    namespace = arg('namespace')
    # As the demo: timeouts on the simulated clock allow the same wall time for a late
    # process at any speed.
    plant = {
        'publish_clock': True,
        'realtime_factor': factor,
        'seed': int(arg('seed')),
        'scenario_file': arg('scenario_file'),
        'command_timeout': min(PLANT_COMMAND_TIMEOUT_S * factor, MAX_SCALED_TIMEOUT_S),
    }
    controller = {
        'autostart': True,
        'use_sim_time': True,
        'controller': arg('controller'),
        'stale_timeout': min(float(arg('stale_timeout')) * factor, MAX_SCALED_TIMEOUT_S),
    }
    return [
        Node(package=PACKAGE, executable='plant_sim', name='plant_sim',
             namespace=namespace, output='screen', emulate_tty=True,
             parameters=[PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                               'plant_sim.yaml']), plant]),
        Node(package=PACKAGE, executable='funnel_controller', name='funnel_controller',
             namespace=namespace, output='screen', emulate_tty=True,
             parameters=[PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                               'funnel_controller.yaml']), controller]),
    ]


def _visualisation(context, *args, **kwargs):
    """robot_state_publisher (the shipped URDF) and RViz, on the simulated clock."""
    namespace = LaunchConfiguration('namespace').perform(context)
    urdf = PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', 'excavator.urdf'])
    return [
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', namespace=namespace, output='screen',
             parameters=[{'robot_description': ParameterValue(FileContent(urdf),
                                                              value_type=str),
                          'use_sim_time': True}]),
        # The config's absolute /robot_description, moved into the namespace.
        Node(package='rviz2', executable='rviz2', name='rviz2', namespace=namespace,
             arguments=['-d', PathJoinSubstitution([FindPackageShare(PACKAGE), 'rviz',
                                                    'excavator.rviz'])],
             remappings=[('/robot_description', 'robot_description')],
             parameters=[{'use_sim_time': True}]),
    ]


def generate_launch_description():
    """Return the launch description (entry point of ``ros2 launch``)."""
    return LaunchDescription([
        DeclareLaunchArgument('controller', default_value='C1',
                              choices=['C1', 'C2', 'C3', 'PID'],
                              description='control law of funnel_controller'),
        DeclareLaunchArgument('scenario_file', default_value='',
                              description='plant disturbances and payloads: a YAML path or '
                              'a name under config/, e.g. scenarios/step.yaml; empty: none'),
        DeclareLaunchArgument('realtime_factor', default_value='1.0',
                              description="simulated s per wall s of the plant's /clock"),
        DeclareLaunchArgument('seed', default_value='0',
                              description="seed of the plant's sensor noise"),
        DeclareLaunchArgument('stale_timeout', default_value=SIM_STALE_TIMEOUT_S,
                              description="s of wall time: the controller's stale_timeout, "
                              'scaled by realtime_factor onto the simulated clock'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node (empty: none)'),
        DeclareLaunchArgument('rviz', default_value='false', choices=['true', 'false'],
                              description='also start robot_state_publisher and RViz'),
        OpaqueFunction(function=_nodes),
        OpaqueFunction(function=_visualisation,
                       condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
