"""
In-process rig of the node tests.

A node under test and a helper node in a private rclpy context on the module's
ROS_DOMAIN_ID, spun by one SingleThreadedExecutor.
"""

import time

import rclpy
from rclpy.executors import SingleThreadedExecutor

TIMEOUT = 20.0       # s, wall: discovery and waits on a busy 2-core machine


class NodeHarness:
    """``make_node(context)`` builds the node under test; ``helper_name`` names the helper."""

    timeout = TIMEOUT

    def __init__(self, domain_id, make_node, helper_name):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = make_node(self.context)
        self.helper = rclpy.create_node(helper_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.helper)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.helper.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_until(self, predicate, timeout=None):
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def spin_for(self, duration):
        self.spin_until(lambda: False, timeout=duration)
