"""
Start and stop the suite's nodes as separate processes (pip users have no ``ros2 launch``).

Each node runs as ``python -m <module>`` with this interpreter, so it works
with or without the console scripts on PATH; its output goes to a log file.
Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the
caller's environment already sets a range.  Stopping sends SIGINT (the nodes
then command 0 V / zero speed and exit), then SIGTERM, then SIGKILL, to the
nodes in the reverse order of their start.
"""

import os
import signal
import subprocess
import sys
import time

__all__ = ['NODE_MODULES', 'ProcessGroup', 'node_environment']

#: Executable name -> module run with ``python -m``.
NODE_MODULES = {
    'simulator': 'vibrobot_ros.nodes.simulator',
    'driver': 'vibrobot_ros.nodes.driver',
    'planner': 'vibrobot_ros.nodes.planner',
    'hardware_bridge': 'vibrobot_ros.nodes.hardware_bridge',
    'record': 'vibrobot_ros.cli',    # `python -m vibrobot_ros.cli record ...`
}


def node_environment(domain_id=None):
    """Environment for a node process: discovery on localhost, optional domain id."""
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not env['ROS_AUTOMATIC_DISCOVERY_RANGE']:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env['PYTHONUNBUFFERED'] = '1'
    return env


class ProcessGroup:
    """Processes started together and stopped together; usable as a context manager."""

    def __init__(self, log_dir, env=None):
        self._log_dir = log_dir
        self._env = env if env is not None else node_environment()
        self._procs = []  # (name, Popen, log file)
        os.makedirs(log_dir, exist_ok=True)

    def start(self, name, module, args=()):
        """Start ``python -m module args...``; its output goes to <log_dir>/<name>.log."""
        log_path = os.path.join(self._log_dir, f'{name}.log')
        log = open(log_path, 'wb')  # noqa: SIM115 -- closed in stop()
        proc = subprocess.Popen([sys.executable, '-m', module, *args], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                env=self._env, start_new_session=True)
        self._procs.append((name, proc, log))
        return proc

    def start_node(self, name, ros_args=()):
        """Start the node ``name`` (a key of :data:`NODE_MODULES`) with ROS arguments."""
        args = ['--ros-args', *ros_args] if ros_args else []
        return self.start(name, NODE_MODULES[name], args)

    def log_path(self, name):
        """Path of the log file of process ``name``."""
        return os.path.join(self._log_dir, f'{name}.log')

    def exited(self):
        """Names and exit codes of the processes that have exited."""
        return [(name, proc.returncode) for name, proc, _ in self._procs
                if proc.poll() is not None]

    def stop(self, name=None, timeout=10.0):
        """Stop one process (or all, newest first): SIGINT, then SIGTERM, then SIGKILL."""
        victims = [item for item in reversed(self._procs) if name in (None, item[0])]
        for _, proc, _ in victims:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for sig in (signal.SIGTERM, signal.SIGKILL):
            for _, proc, _ in victims:
                try:
                    proc.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    proc.send_signal(sig)
            deadline = time.monotonic() + 3.0
        for item in victims:
            item[1].wait()
            item[2].close()
            self._procs.remove(item)
        return [(n, p.returncode) for n, p, _ in victims]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
