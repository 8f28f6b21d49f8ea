"""
Start and stop the suite's nodes as separate processes (pip users have no ``ros2 launch``).

Each node runs as ``python -m <module>`` with this interpreter, so it works
with or without the console scripts on PATH; its output goes to a log file.
Every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the
caller's environment already sets a range, and (on Linux) is sent SIGTERM if
the process that started it dies, so a crashed or killed supervisor leaves no
orphans.  Stopping sends SIGTERM (a running node treats it as SIGINT: it
commands 0 V / zero speed and exits with status 0; a node still importing
ends quietly, where SIGINT would print a KeyboardInterrupt traceback into its
log), then SIGTERM again, then SIGKILL, to the nodes in the reverse order of
their start.
"""

import ctypes
import os
import signal
import subprocess
import sys
import time

__all__ = ['MAX_DOMAIN_ID', 'NODE_MODULES', 'ProcessGroup', 'check_domain_id', 'last_log_line',
           'node_environment']

#: Executable name -> module run with ``python -m``.
NODE_MODULES = {
    'simulator': 'vibrobot_ros.nodes.simulator',
    'driver': 'vibrobot_ros.nodes.driver',
    'planner': 'vibrobot_ros.nodes.planner',
    'velocity': 'vibrobot_ros.nodes.velocity',
    'hardware_bridge': 'vibrobot_ros.nodes.hardware_bridge',
    'view': 'vibrobot_ros.nodes.view',
    'record': 'vibrobot_ros.cli',    # `python -m vibrobot_ros.cli record ...`
}


#: The largest ROS_DOMAIN_ID Fast DDS's default port mapping allows (port 7400 + 250 d + ...
#: must stay below 65536); a larger one fails inside every node ("Calculated port number
#: is too high").
MAX_DOMAIN_ID = 232


def check_domain_id(domain_id=None):
    """
    Return the domain id the nodes will use (``domain_id``, else ``ROS_DOMAIN_ID``, else None).

    ValueError naming ``--domain-id`` or ``ROS_DOMAIN_ID`` if it is not an
    integer in 0-:data:`MAX_DOMAIN_ID`.
    """
    if domain_id is None:
        raw = os.environ.get('ROS_DOMAIN_ID', '').strip()
        if not raw:
            return None
        try:
            value = int(raw)
        except ValueError:
            raise ValueError(f'ROS_DOMAIN_ID={raw!r} is not an integer (0-{MAX_DOMAIN_ID})') \
                from None
        where = f'ROS_DOMAIN_ID={raw}'
    else:
        value, where = int(domain_id), f'--domain-id {domain_id}'
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f'{where}: must be in 0-{MAX_DOMAIN_ID} (Fast DDS derives its ports '
                         'from it; a larger id gives ports beyond 65535)')
    return value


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


_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    """Run in the child before exec: SIGTERM when the parent dies (Linux; else nothing)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    except (OSError, AttributeError):
        pass


def last_log_line(path, limit=300):
    """
    Return the last line of a log that says why a process ended, or ''.

    Skips blank lines and the frames of a Python traceback, so an exception
    gives its ``Type: message`` line; a line longer than ``limit`` is cut.
    """
    try:
        with open(path, 'rb') as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 16384))
            lines = f.read().decode('utf-8', 'replace').splitlines()
    except OSError:
        return ''
    for line in reversed(lines):
        text = line.strip()
        if text and not line.startswith(' ') and not text.startswith('Traceback') and \
                not set(text) <= set('^~ '):
            return text if len(text) <= limit else text[:limit - 3] + '...'
    return ''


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
                                env=self._env, start_new_session=True,
                                preexec_fn=_die_with_parent if sys.platform == 'linux' else None)
        self._procs.append((name, proc, log))
        return proc

    def start_node(self, name, ros_args=(), label=None):
        """
        Start the node ``name`` (a key of :data:`NODE_MODULES`) with ROS arguments.

        ``label``: the process's name in this group and its log's (default ``name``;
        e.g. ``r1_planner`` for one of several planners).
        """
        args = ['--ros-args', *ros_args] if ros_args else []
        return self.start(label or name, NODE_MODULES[name], args)

    def log_path(self, name):
        """Path of the log file of process ``name``."""
        return os.path.join(self._log_dir, f'{name}.log')

    def exited(self):
        """Names and exit codes of the processes that have exited."""
        return [(name, proc.returncode) for name, proc, _ in self._procs
                if proc.poll() is not None]

    @property
    def log_dir(self):
        """The folder of the log files."""
        return self._log_dir

    @property
    def names(self):
        """Names of the processes started and not yet stopped, in start order."""
        return [name for name, _, _ in self._procs]

    def pids(self):
        """``{name: pid}`` of the processes started and not yet stopped."""
        return {name: proc.pid for name, proc, _ in self._procs}

    def describe_exit(self, name, code):
        """One line: how process ``name`` ended and the last line of its log."""
        how = (f'was killed by {signal.Signals(-code).name}' if code is not None and code < 0
               else f'exited with status {code}')
        why = last_log_line(self.log_path(name))
        return f'{name} {how}' + (f': {why}' if why else '') + f' (log: {self.log_path(name)})'

    def stop(self, name=None, timeout=10.0):
        """Stop one process (or all, newest first): SIGTERM, again after ``timeout``, SIGKILL."""
        victims = [item for item in reversed(self._procs) if name in (None, item[0])]
        for _, proc, _ in victims:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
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
