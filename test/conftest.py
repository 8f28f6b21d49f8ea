"""Shared test setup: ROS 2 stays on localhost, one ROS_DOMAIN_ID per test module."""

import fcntl
import os
import signal
import sys
import tempfile
import zlib

import pytest

# Every ROS process a test starts (in-process rclpy or a spawned node) discovers peers
# on this machine only.  Forced, not defaulted: a developer's shell may say otherwise.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# A run started in the background by a shell without job control (`cmd &` in a script, some
# CI runners) inherits SIGINT ignored, and so would every process a test starts: the nodes,
# the demo and the study would then shrug off the Ctrl-C the tests send them.  A Python
# handler here is reset to the default in every child (exec), which then handles SIGINT
# as a user's terminal would deliver it.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _domain_ids():
    """
    Return the domain ids the modules draw from: 1-100, or VIBROBOT_TEST_DOMAINS=START-STOP.

    Fast DDS accepts ids 0-232 with its default ports; 0 is the shared default and is
    never used.  Separate ranges let several test runs share one machine.
    """
    spec = os.environ.get('VIBROBOT_TEST_DOMAINS', '1-100')
    try:
        start, stop = (int(part) for part in spec.split('-'))
    except ValueError:
        raise RuntimeError(f"VIBROBOT_TEST_DOMAINS={spec!r}: expected 'START-STOP'") from None
    if not 1 <= start <= stop <= 232:
        raise RuntimeError(f'VIBROBOT_TEST_DOMAINS={spec!r}: ids must lie in 1-232')
    return range(start, stop + 1)


DOMAIN_IDS = _domain_ids()
_assigned = {}  # test module name -> ROS_DOMAIN_ID


def _assign_domain_ids(module_names):
    """Give each module a distinct id: a stable hash of its name, probing on collisions."""
    taken = set(_assigned.values())
    for name in sorted(set(module_names) - set(_assigned)):
        if len(taken) == len(DOMAIN_IDS):
            raise RuntimeError(f'more than {len(DOMAIN_IDS)} test modules use ROS')
        slot = zlib.crc32(name.encode()) % len(DOMAIN_IDS)
        while DOMAIN_IDS[slot] in taken:
            slot = (slot + 1) % len(DOMAIN_IDS)
        _assigned[name] = DOMAIN_IDS[slot]
        taken.add(DOMAIN_IDS[slot])


# Modules that run node processes or minutes of simulation: collected first, so that the
# test workers (pytest-xdist --dist loadfile hands out whole modules in collection order)
# fill the end of the run with short modules instead of one long one running alone.
LONG_MODULES = ('test_system_', 'test_cli_demo', 'test_study', 'test_reproduce',
                'test_cli_bringup', 'test_physics_simulation')


def _runs_long(item):
    return os.path.basename(str(item.fspath)).startswith(LONG_MODULES)


def pytest_collection_modifyitems(session, config, items):
    # Assign from the whole collected set, so the ids are the same in every process of
    # a run (pytest-xdist workers collect the same modules) and never collide.
    _assign_domain_ids(item.module.__name__ for item in items
                       if getattr(item, 'module', None) is not None)
    items.sort(key=lambda item: not _runs_long(item))     # stable: modules stay whole


def domain_id_for(module_name):
    """Return the ROS_DOMAIN_ID of a test module (assigned on first use)."""
    if module_name not in _assigned:
        _assign_domain_ids([module_name])
    return _assigned[module_name]


def node_env(domain_id, **extra):
    """Environment for a spawned node process: localhost discovery, the given domain."""
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain_id),
               PYTHONUNBUFFERED='1')
    env.update({key: str(value) for key, value in extra.items()})
    return env


def _cpu_lock_path():
    """One lock file per test run, shared by its pytest-xdist workers."""
    run = os.environ.get('PYTEST_XDIST_TESTRUNUID') or f'pid{os.getpid()}'
    return os.path.join(tempfile.gettempdir(), f'vibrobot-tests-{run}.cpu-lock')


@pytest.fixture(scope='module', autouse=True)
def cpu_lock():
    """
    Hold the CPU lock shared while a test module runs (every module).

    A test that fills both cores on purpose (busy loops) takes it exclusive
    (:func:`exclusive_cpu`), so that it neither starves another worker's
    tests (node processes wait in wall-clock time; a few tests time
    themselves) nor shares the cores it is meant to measure with them.
    """
    with open(_cpu_lock_path(), 'a') as lock:
        fcntl.flock(lock, fcntl.LOCK_SH)
        try:
            yield lock
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture
def exclusive_cpu(cpu_lock):
    """Hold the CPU lock exclusive for one test (then shared again)."""
    fcntl.flock(cpu_lock, fcntl.LOCK_EX)   # waits until no other module runs ROS nodes
    try:
        yield
    finally:
        fcntl.flock(cpu_lock, fcntl.LOCK_SH)


@pytest.fixture(scope='module')
def ros_domain_id(request, cpu_lock):
    """ROS_DOMAIN_ID of this test module, also set in os.environ while the module runs."""
    domain_id = domain_id_for(request.module.__name__)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv('ROS_DOMAIN_ID', str(domain_id))
        yield domain_id


@pytest.fixture(scope='module')
def ros_env(ros_domain_id):
    """
    Return a function ``(**extra) -> env`` for node processes of this test module.

    Start nodes with ``subprocess.Popen([sys.executable, ...], env=ros_env())`` (the
    venv's own Python, see ros2-on-pypi notes) so they share this module's domain.
    """
    def make(**extra):
        return node_env(ros_domain_id, **extra)
    return make


@pytest.fixture(scope='session')
def python_executable():
    """Interpreter for spawned node processes (the one running the tests)."""
    return sys.executable


def pytest_configure(config):
    for marker in ('linter', 'flake8', 'pep257', 'xmllint'):
        config.addinivalue_line('markers', f'{marker}: {marker} checks (as ament runs them)')
