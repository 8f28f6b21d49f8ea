"""
Backend contract of the hardware bridge, modelled on ros2_control's ``SystemInterface``.

ros2_control drives a hardware component through a life cycle
(``on_configure``, ``on_activate``, ``on_deactivate``, ``on_cleanup``,
``on_error``) and, while it is active, calls ``read()`` then ``write()`` every
cycle.  :class:`SystemBackend` keeps those names and states:

    UNCONFIGURED --on_configure--> INACTIVE --on_activate--> ACTIVE
    ACTIVE --on_deactivate--> INACTIVE --on_cleanup--> UNCONFIGURED
    any --(a failed transition, read or write)--> ERROR --on_configure--> INACTIVE

Each transition returns a :class:`CallbackReturn`.  ``read`` returns the
board's reports since the last call (:class:`Reports`: motor states and
board status reports); ``write`` sends one host command (:class:`
VoltageCommand`, :class:`SpeedCommand`, :class:`StopCommand`,
:class:`ProgramCommand`) or, with none, keeps the link alive.  A command the
board cannot take (no board loop, a refused program) is not a failure: it
comes back as a reason in words.  A failure of the link calls
:meth:`SystemBackend.on_error`, which puts the hardware in its safe state
(every motor 0 V, as far as the link still allows) and records the reason in
``last_error``; the bridge then retries ``on_configure`` / ``on_activate``
(reconnection).  Subclasses implement the ``_configure``, ``_activate``,
``_deactivate``, ``_cleanup``, ``_safe_state``, ``_read`` and ``_write``
hooks and raise :class:`HardwareError` on failure; the public methods handle
the state machine.
"""

from dataclasses import dataclass, field
import enum
import math
from typing import Tuple

__all__ = ['BackendState', 'BoardInfo', 'CallbackReturn', 'HardwareError', 'MotorStates',
           'ProgramCommand', 'Reports', 'ReturnType', 'SpeedCommand', 'StopCommand',
           'SystemBackend', 'VoltageCommand']


class BackendState(enum.Enum):
    """Life-cycle states (ros2_control's primary states, plus its error processing)."""

    UNCONFIGURED = 'unconfigured'
    INACTIVE = 'inactive'
    ACTIVE = 'active'
    ERROR = 'error'


class CallbackReturn(enum.Enum):
    """Result of a life-cycle transition."""

    SUCCESS = 'success'
    FAILURE = 'failure'
    ERROR = 'error'


class ReturnType(enum.Enum):
    """Result of ``read``/``write``."""

    OK = 'ok'
    ERROR = 'error'


class HardwareError(RuntimeError):
    """The hardware or its link failed; the message says how."""


@dataclass(frozen=True)
class BoardInfo:
    """What the board told at configuration (HELLO_ACK)."""

    board_id: str = ''
    protocol_version: int = 0
    n_motors: int = 3
    speed_sensing: bool = False
    position_sensing: bool = False
    current_sensing: bool = False
    angle_terms: bool = False       # applies angle-locked voltage terms (protocol v2, bit 3)
    board_loop: bool = False        # runs the fast loop (protocol v3, bit 4)
    report_period_s: float = math.nan
    watchdog_s: float = math.nan    # link watchdog, or the board loop's command timeout; 0 off
    v_max: float = math.nan

    @property
    def kind(self):
        """'board loop' or 'voltage pass-through' (or 'not connected')."""
        if not self.protocol_version:
            return 'not connected'
        return 'board loop' if self.board_loop else 'voltage pass-through'


@dataclass
class MotorStates:
    """One STATE report of motors D, E, F; None where the board does not sense it."""

    stamp: float = math.nan                       # sampling time, host monotonic clock [s]
    board_time: float = math.nan                  # the board's clock [s]
    voltages: Tuple[float, float, float] = (0.0, 0.0, 0.0)   # applied by the board [V]
    positions: Tuple[float, float, float] = None  # unwrapped angles [rad]
    velocities: Tuple[float, float, float] = None  # [rad/s]
    currents: Tuple[float, float, float] = None   # [A]
    enabled: bool = False
    watchdog_tripped: bool = False
    fault: bool = False
    extra: dict = field(default_factory=dict)


@dataclass
class Reports:
    """What the board sent since the last read: STATE reports and status reports, oldest first."""

    states: list = field(default_factory=list)      # MotorStates
    statuses: list = field(default_factory=list)    # vibrobot_ros.board.BoardStatus


@dataclass(frozen=True)
class VoltageCommand:
    """Drive the motors at ``volts`` [V] with angle-locked ``sin_term``, ``cos_term`` [V]."""

    volts: Tuple[float, float, float]
    sin_term: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    cos_term: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def moving(self):
        """True unless every value is 0 (a stop)."""
        return any(float(v) != 0.0 for v in (*self.volts, *self.sin_term, *self.cos_term))


@dataclass(frozen=True)
class SpeedCommand:
    """Run the motors at the signed speeds ``omega`` [rad/s] (the board's speed loop)."""

    omega: Tuple[float, float, float]


@dataclass(frozen=True)
class StopCommand:
    """Every motor to 0 V, the board's queue cleared."""

    reason: str = 'stop'


@dataclass(frozen=True)
class ProgramCommand:
    """Run a :class:`~vibrobot_ros.board.program.Program` (``append``: after the running one)."""

    program: object
    append: bool = False


class SystemBackend:
    """Life-cycle state machine over the hooks a concrete backend implements."""

    def __init__(self):
        self.state = BackendState.UNCONFIGURED
        self.last_error = ''
        self.errors = 0
        self.info = BoardInfo()

    # -- hooks (override) ----------------------------------------------------------------
    def _configure(self):
        """Open the link and identify the hardware; return a :class:`BoardInfo`."""
        raise NotImplementedError

    def _activate(self):
        """Enable the motors at 0 V."""
        raise NotImplementedError

    def _deactivate(self):
        """Stop and disable the motors."""
        raise NotImplementedError

    def _cleanup(self):
        """Close the link."""
        raise NotImplementedError

    def _safe_state(self):
        """Best effort 0 V and disable, then close the link; must not raise."""
        raise NotImplementedError

    def _read(self, timeout):
        """Process input for up to ``timeout`` s; return the :class:`Reports` since the last."""
        raise NotImplementedError

    def _write(self, command):
        """Send ``command`` (None: keep the link alive); return '' or why it cannot go."""
        raise NotImplementedError

    # -- life cycle ------------------------------------------------------------------------
    def _fail(self, exc):
        self.on_error(str(exc))
        return CallbackReturn.ERROR

    def on_configure(self):
        """UNCONFIGURED or ERROR -> INACTIVE (opens the link)."""
        if self.state not in (BackendState.UNCONFIGURED, BackendState.ERROR):
            return CallbackReturn.FAILURE
        try:
            self.info = self._configure()
        except HardwareError as exc:
            return self._fail(exc)
        self.state = BackendState.INACTIVE
        return CallbackReturn.SUCCESS

    def on_activate(self):
        """INACTIVE -> ACTIVE (motors enabled at 0 V)."""
        if self.state is not BackendState.INACTIVE:
            return CallbackReturn.FAILURE
        try:
            self._activate()
        except HardwareError as exc:
            return self._fail(exc)
        self.state = BackendState.ACTIVE
        return CallbackReturn.SUCCESS

    def on_deactivate(self):
        """ACTIVE -> INACTIVE (stopped, motors disabled)."""
        if self.state is not BackendState.ACTIVE:
            return CallbackReturn.FAILURE
        try:
            self._deactivate()
        except HardwareError as exc:
            return self._fail(exc)
        self.state = BackendState.INACTIVE
        return CallbackReturn.SUCCESS

    def on_cleanup(self):
        """INACTIVE -> UNCONFIGURED (closes the link)."""
        if self.state is not BackendState.INACTIVE:
            return CallbackReturn.FAILURE
        try:
            self._cleanup()
        except HardwareError as exc:
            return self._fail(exc)
        self.state = BackendState.UNCONFIGURED
        return CallbackReturn.SUCCESS

    def on_error(self, reason):
        """Enter ERROR: safe state (0 V where the link allows), link closed; keep the reason."""
        self.last_error = reason
        self.errors += 1
        self.state = BackendState.ERROR
        try:
            self._safe_state()
        except Exception:  # noqa: BLE001 -- the safe state is best effort by contract
            pass
        return CallbackReturn.SUCCESS

    def shutdown(self):
        """Deactivate and clean up from any state (for a clean exit); never raises."""
        if self.state is BackendState.ACTIVE:
            self.on_deactivate()
        if self.state is BackendState.INACTIVE:
            self.on_cleanup()
        if self.state is BackendState.ERROR:
            try:
                self._safe_state()
            except Exception:  # noqa: BLE001
                pass

    # -- cyclic --------------------------------------------------------------------------------
    def read(self, timeout=0.0):
        """
        Process the hardware's input for up to ``timeout`` s.

        Returns ``(ReturnType, Reports or None)``: the reports since the last
        read; ERROR (and the error state) on a failure.
        """
        if self.state not in (BackendState.INACTIVE, BackendState.ACTIVE):
            return ReturnType.ERROR, None
        try:
            return ReturnType.OK, self._read(timeout)
        except HardwareError as exc:
            self.on_error(str(exc))
            return ReturnType.ERROR, None

    def write(self, command=None):
        """
        Send a host command (ACTIVE only), or with None keep the link alive.

        Returns ``(ReturnType, reason)``: ``reason`` is '' when the command went
        out, else why the board cannot take it (the link is fine); ERROR (and
        the error state) when the link failed.  INACTIVE, only the link is
        kept alive and a command is refused.
        """
        if self.state is BackendState.INACTIVE:
            if command is not None:
                return ReturnType.OK, 'the motors are disabled (backend inactive)'
        elif self.state is not BackendState.ACTIVE:
            return ReturnType.ERROR, f'no link to the board ({self.state.value})'
        try:
            return ReturnType.OK, self._write(command)
        except HardwareError as exc:
            self.on_error(str(exc))
            return ReturnType.ERROR, str(exc)
