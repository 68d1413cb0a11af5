# SPDX-License-Identifier: Apache-2.0
"""E-stop latency and the loop's worst gap while a huge trajectory arrives.

    python scripts/estop_latency.py [points] [--frozen]    # default 200000 points

funnel_controller runs in this process with run_node's threads (GroupExecutor for the
main thread, SafetyThread for the e-stop), PID, system clock, fed at 200 Hz. A child
process publishes one trajectory of ``points`` points; meanwhile /emergency_stop true
is published every 50 ms for 4 s and the time to the next /valve_voltages message is
taken. Prints the latency's p50, p99 and max, how many presses took longer than the
20 ms goal (two periods), and the loop's largest tick gap. With
``--frozen`` the node freezes the process's heap at configure, as the executable does
(``funnel_controller``'s ``main``: ``freeze_gc=True``).
"""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np


def publish(points: int) -> None:
    import rclpy
    from trajectory_msgs.msg import JointTrajectory

    from exca_funnel_control.ros.common import joint_trajectory_msg
    rclpy.init()
    node = rclpy.create_node('estop_latency_big_trajectory')
    pub = node.create_publisher(JointTrajectory, '/funnel_controller/joint_trajectory', 10)
    msg = joint_trajectory_msg(np.arange(1, points + 1) * 1e-3,
                               np.tile([0.1656, -0.8577, -1.4024], (points, 1)))
    deadline = time.time() + 10.0
    while pub.get_subscription_count() == 0 and time.time() < deadline:
        time.sleep(0.01)
    time.sleep(0.3)
    print('PUBLISH', time.monotonic(), flush=True)
    pub.publish(msg)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


def main(points: int, frozen: bool = False) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, Float64MultiArray

    from exca_funnel_control.ros.common import float_array_msg, joint_state_msg, PRESSURE_LABELS
    from exca_funnel_control.ros.controller_node import FunnelControllerNode
    from exca_funnel_control.ros.process import GroupExecutor, SafetyThread
    from exca_plant_sim.plant import ExcavatorPlant
    q0 = np.array([0.1656, -0.8577, -1.4024])
    p0 = ExcavatorPlant().equilibrium(q0)[6:12]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    # stale_timeout 5 s: this measures the e-stop, not this VM's scheduling gaps
    node = FunnelControllerNode(context=ctx, parameter_overrides=[
        Parameter('autostart', value=True), Parameter('controller', value='PID'),
        Parameter('stale_timeout', value=5.0)], freeze_gc=frozen)
    main_ex = GroupExecutor(context=ctx, exclude=[node.safety_callback_group])
    main_ex.add_node(node)
    safety = SafetyThread(node, node.safety_callback_group).start()
    ticks: list[float] = []
    tick = node.control_timer.callback
    node.control_timer.callback = lambda: (ticks.append(time.monotonic()), tick())
    peer = Node('estop_latency_peer', context=ctx)
    peer_ex = SingleThreadedExecutor(context=ctx)
    peer_ex.add_node(peer)
    commands: list[float] = []
    peer.create_subscription(Float64MultiArray, '/valve_voltages',
                             lambda m: commands.append(time.monotonic()),
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    pub_joints = peer.create_publisher(JointState, '/joint_states', 10)
    pub_pressures = peer.create_publisher(Float64MultiArray, '/cylinder_pressures', 10)
    pub_estop = peer.create_publisher(Bool, '/emergency_stop', 10)
    running = True

    def spin(executor: object) -> None:
        while running:
            executor.spin_once(timeout_sec=0.005)

    threads = [threading.Thread(target=spin, args=(e,), daemon=True) for e in (main_ex, peer_ex)]
    for t in threads:
        t.start()

    def feed() -> None:
        pub_joints.publish(joint_state_msg(node.get_clock().now().nanoseconds * 1e-9, q0))
        pub_pressures.publish(float_array_msg(p0, PRESSURE_LABELS))

    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        feed()
        time.sleep(0.005)
    child = subprocess.Popen([sys.executable, __file__, '--publish', str(points)],
                             stdout=subprocess.PIPE, text=True)
    t_pub = float(child.stdout.readline().split()[1])
    latencies = []
    end = time.monotonic() + 4.0
    while time.monotonic() < end:
        n, t0 = len(commands), time.monotonic()
        pub_estop.publish(Bool(data=True))
        while len(commands) == n and time.monotonic() < t0 + 2.0:
            time.sleep(0.0005)
        latencies.append(time.monotonic() - t0)
        feed()
        time.sleep(0.05)
    child.wait()
    gaps = np.diff([t for t in ticks if t > t_pub - 0.5])
    heap = ', frozen heap' if frozen else ''
    ms = np.array(latencies) * 1e3
    print(f"{points} points{heap}: e-stop to 0 V p50 {np.median(ms):.1f} ms, p99 "
          f"{np.percentile(ms, 99):.1f} ms, max {ms.max():.1f} ms ({len(ms)} presses, "
          f"{int(np.sum(ms > 20.0))} over the 20 ms goal); loop's worst gap "
          f"{gaps.max() * 1e3:.0f} ms")
    running = False
    for t in threads:
        t.join(2.0)
    safety.stop()
    main_ex.shutdown()
    peer_ex.shutdown()
    node.destroy_node()
    peer.destroy_node()
    rclpy.try_shutdown(context=ctx)


if __name__ == '__main__':
    if len(sys.argv) > 2 and sys.argv[1] == '--publish':
        publish(int(sys.argv[2]))
    else:
        args = [a for a in sys.argv[1:] if a != '--frozen']
        main(int(args[0]) if args else 200000, frozen='--frozen' in sys.argv[1:])
