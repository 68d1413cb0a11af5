# SPDX-License-Identifier: Apache-2.0
r"""funnel_controller alone, against a real bench or bridge: started, not armed.

    ros2 launch exca_funnel_control bench.launch.py \
        params_file:=/path/to/gains.yaml machine_file:=/path/to/machine.yaml \
        joints:='[boom, stick, tool]' valve_sign:='[1, -1, 1]'
    ros2 lifecycle set /funnel_controller configure
    ros2 lifecycle set /funnel_controller activate

The controller starts unconfigured and commands nothing until an operator configures
and activates it (``autostart`` is forced false here, whatever the parameter file
says). ``params_file`` (default: the shipped config/funnel_controller.yaml) carries the
gains and every other parameter; each argument of :data:`CONTROLLER_PARAMETER_ARGS`
left empty keeps that file's value, a given one overrides it. Array values are YAML
lists; a number is converted to the parameter's type (1 to 1.0 for a double).
``rviz:=true`` adds robot_state_publisher and RViz, which show the arm from the
bridge's /joint_states (its joint names must be the URDF's). ``realtime_priority:=50``
runs the controller under SCHED_FIFO (:func:`realtime_prefix`), so that other work on
the machine cannot hold back its e-stop path.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import FileContent, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare
import yaml

PACKAGE = 'exca_funnel_control'

#: Launch arguments that override the funnel_controller parameter of the same name when
#: not empty: name -> (ROS type, description). The types are the node's declarations
#: (docs/ros_interface.md; test_packaging.py holds them equal), so that a value like 1
#: is passed as the double 1.0.
CONTROLLER_PARAMETER_ARGS = {
    'machine_file': ('string', 'machine description YAML (empty: the packaged '
                               "config/excavator.yaml, or the params file's)"),
    'urdf_file': ('string', 'URDF of the arm (empty: the packaged config/excavator.urdf)'),
    'controller': ('string', 'control law: C1, C2, C3 or PID'),
    'measured_deadband_V': ('double', 'V: valve deadband measured by '
                                      '`exca_eval deadband --ros`'),
    'joints': ('string[]', "the bridge's joint names, boom, arm, bucket"),
    'pressure_layout': ('string[]', 'order of the six values of /cylinder_pressures'),
    'valve_sign': ('integer[]', 'valve polarity per joint, 1 or -1'),
    'valve_scale': ('double[]', 'valve scale per joint'),
    'stamp_source': ('string', 'sample ages from header.stamp (header) or arrival '
                               '(receive)'),
    'estop_heartbeat_timeout': ('double', 's: fail safe without /emergency_stop for this '
                                          'long; 0: off'),
    'hardware_id': ('string', 'hardware_id of the /diagnostics statuses'),
    'stale_timeout': ('double', 's: inputs older than this give 0 V and a latched fault'),
}


def _number(value, kind):
    """``value`` as a Python float (double) or int (integer); TypeError if it is neither."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError
    if kind == 'integer':
        if value != int(value):
            raise TypeError
        return int(value)
    return float(value)


def typed(name, text, kind):
    """Return the launch argument ``text`` as a value of the ROS type ``kind``.

    ``kind``: string, double, integer, or one of them with ``[]`` (a YAML list). Raises
    ValueError naming the argument when the text is no such value.
    """
    if kind == 'string':
        return text
    try:
        value = yaml.safe_load(text)
        if kind in ('double', 'integer'):
            return _number(value, kind)
        if kind.endswith('[]'):
            item = kind[:-2]
            if not isinstance(value, list) or not value:
                raise TypeError
            if item == 'string':
                return [str(v) for v in value]
            if item in ('double', 'integer'):
                return [_number(v, item) for v in value]
    except (TypeError, ValueError, yaml.YAMLError):
        raise ValueError(f'launch argument {name}:={text!r}: not a {kind}') from None
    raise ValueError(f'launch argument {name}: unknown type {kind!r}')


def realtime_prefix(text):
    """Return the command prefix of launch argument ``realtime_priority``.

    ``0``: none (normal scheduling); 1-99: ``chrt -f N``, the node's process and its
    threads under SCHED_FIFO at priority N (docs/ros_interface.md, "Threads"). That needs
    CAP_SYS_NICE or an rtprio limit (``ulimit -r``) of at least N; without it chrt fails
    and the node does not start. Raises ValueError on anything else.
    """
    try:
        value = yaml.safe_load(text)
        priority = _number(value, 'integer')
    except (TypeError, ValueError, yaml.YAMLError):
        priority = -1
    if not 0 <= priority <= 99:
        raise ValueError(f'launch argument realtime_priority:={text!r}: not an integer '
                         '0..99')
    return f'chrt -f {priority}' if priority else None


def _controller(context, *args, **kwargs):
    """funnel_controller with the params file and the given overrides."""
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    overrides = {name: typed(name, arg(name), kind)
                 for name, (kind, _) in CONTROLLER_PARAMETER_ARGS.items() if arg(name) != ''}
    # Not armed: an operator configures and activates it (docs/ros_interface.md, Lifecycle).
    controller = {'autostart': False,
                  'use_sim_time': arg('use_sim_time') == 'true',
                  **overrides}
    return [
        Node(package=PACKAGE, executable='funnel_controller', name='funnel_controller',
             namespace=arg('namespace'), output='screen', emulate_tty=True,
             prefix=realtime_prefix(arg('realtime_priority')),
             arguments=['--ros-args', '--log-level', arg('log_level')],
             parameters=[LaunchConfiguration('params_file'), controller]),
    ]


def _visualisation(context, *args, **kwargs):
    """robot_state_publisher (the controller's URDF) and RViz."""
    namespace = LaunchConfiguration('namespace').perform(context)
    urdf_file = LaunchConfiguration('urdf_file').perform(context)
    urdf = urdf_file or PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                              'excavator.urdf'])
    sim_time = LaunchConfiguration('use_sim_time').perform(context) == 'true'
    return [
        Node(package='robot_state_publisher', executable='robot_state_publisher',
             name='robot_state_publisher', namespace=namespace, output='screen',
             parameters=[{'robot_description': ParameterValue(FileContent(urdf),
                                                              value_type=str),
                          'use_sim_time': sim_time}]),
        # The config's absolute /robot_description, moved into the namespace.
        Node(package='rviz2', executable='rviz2', name='rviz2', namespace=namespace,
             arguments=['-d', PathJoinSubstitution([FindPackageShare(PACKAGE), 'rviz',
                                                    'excavator.rviz'])],
             remappings=[('/robot_description', 'robot_description')],
             parameters=[{'use_sim_time': sim_time}]),
    ]


def generate_launch_description():
    """Return the launch description (entry point of ``ros2 launch``)."""
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), 'config',
                                                'funnel_controller.yaml']),
            description='parameter file of funnel_controller: gains and all else'),
        *(DeclareLaunchArgument(name, default_value='',
                                description=f'{text} ({kind}; empty: from params_file)')
          for name, (kind, text) in CONTROLLER_PARAMETER_ARGS.items()),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              choices=['true', 'false'],
                              description='run on /clock (a simulated or replayed bench)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of every node (empty: none)'),
        DeclareLaunchArgument('realtime_priority', default_value='0',
                              description='SCHED_FIFO priority of funnel_controller '
                                          '(chrt -f N; 0: normal scheduling)'),
        DeclareLaunchArgument('log_level', default_value='info',
                              description='log level of funnel_controller'),
        DeclareLaunchArgument('rviz', default_value='false', choices=['true', 'false'],
                              description='also start robot_state_publisher and RViz'),
        OpaqueFunction(function=_controller),
        OpaqueFunction(function=_visualisation,
                       condition=IfCondition(LaunchConfiguration('rviz'))),
    ])
