"""A plain rclpy talker the qddleg project did not write, for the ROS CLI verb tests.

demo_nodes_py's talker with two declared parameters: publishes std_msgs/String
``Hello World: N`` on ``chatter`` every ``1 / rate_hz`` seconds and a latched (transient
local) sensor_msgs/JointState on ``latched_state``. No qddleg import, no qddleg helpers.
"""

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String


class Talker(Node):
    def __init__(self):
        super().__init__("talker")
        self.declare_parameter("rate_hz", 20.0)
        self.declare_parameter("greeting", "Hello World")
        self.declare_parameter("joints", ["a", "b"])
        self.i = 0
        self.pub = self.create_publisher(String, "chatter", 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.latched = self.create_publisher(JointState, "latched_state", latched)
        state = JointState(name=["a", "b"], position=[0.5, -1.25], velocity=[], effort=[3.0])
        state.header.frame_id = "base"
        self.latched.publish(state)
        period = 1.0 / self.get_parameter("rate_hz").value
        self.timer = self.create_timer(period, self.timer_callback)

    def timer_callback(self):
        msg = String()
        msg.data = f"{self.get_parameter('greeting').value}: {self.i}"
        self.i += 1
        self.pub.publish(msg)


def main(args=None):
    rclpy.init(args=args)
    node = Talker()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv)
