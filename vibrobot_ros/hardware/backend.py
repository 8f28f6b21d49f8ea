"""
Backend contract of the hardware bridge, modelled on ros2_control's ``SystemInterface``.

ros2_control drives a hardware component through a life cycle
(``on_configure``, ``on_activate``, ``on_deactivate``, ``on_cleanup``,
``on_error``) and, while it is active, calls ``read()`` then ``write()`` every
control period.  :class:`SystemBackend` keeps those names and states:

    UNCONFIGURED --on_configure--> INACTIVE --on_activate--> ACTIVE
    ACTIVE --on_deactivate--> INACTIVE --on_cleanup--> UNCONFIGURED
    any --(a failed transition, read or write)--> ERROR --on_configure--> INACTIVE

Each transition returns a :class:`CallbackReturn`; ``read``/``write`` return
a :class:`ReturnType`.  Any failure calls :meth:`SystemBackend.on_error`,
which puts the hardware in its safe state (every motor 0 V, as far as the
link still allows) and records the reason in ``last_error``; the bridge then
retries ``on_configure`` / ``on_activate`` (reconnection).  Subclasses
implement the ``_configure``, ``_activate``, ``_deactivate``, ``_cleanup``,
``_safe_state``, ``_read`` and ``_write`` hooks and raise
:class:`HardwareError` on failure; the public methods handle the state
machine.
"""

from dataclasses import dataclass, field
import enum
import math
from typing import Tuple

__all__ = ['BackendState', 'BoardInfo', 'CallbackReturn', 'HardwareError', 'MotorStates',
           'ReturnType', 'SystemBackend']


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
    report_period_s: float = math.nan
    watchdog_s: float = math.nan
    v_max: float = math.nan


@dataclass
class MotorStates:
    """The newest state of motors D, E, F; None where the board does not sense it."""

    stamp: float = math.nan                       # sampling time, host monotonic clock [s]
    voltages: Tuple[float, float, float] = (0.0, 0.0, 0.0)   # applied by the board [V]
    positions: Tuple[float, float, float] = None  # unwrapped angles [rad]
    velocities: Tuple[float, float, float] = None  # [rad/s]
    currents: Tuple[float, float, float] = None   # [A]
    enabled: bool = False
    watchdog_tripped: bool = False
    fault: bool = False
    extra: dict = field(default_factory=dict)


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
        """Command 0 V and disable the motors."""
        raise NotImplementedError

    def _cleanup(self):
        """Close the link."""
        raise NotImplementedError

    def _safe_state(self):
        """Best effort 0 V and disable, then close the link; must not raise."""
        raise NotImplementedError

    def _read(self, timeout):
        """Process input for up to ``timeout`` s; return the new MotorStates or None."""
        raise NotImplementedError

    def _write(self, volts, sin_term, cos_term):
        """Send the voltages and their angle-locked terms (and the heartbeat when due)."""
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
        """ACTIVE -> INACTIVE (0 V, motors disabled)."""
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

        Returns ``(ReturnType, MotorStates or None)``: the newest report if
        one arrived, None otherwise; ERROR (and the error state) on a failure.
        """
        if self.state not in (BackendState.INACTIVE, BackendState.ACTIVE):
            return ReturnType.ERROR, None
        try:
            return ReturnType.OK, self._read(timeout)
        except HardwareError as exc:
            self.on_error(str(exc))
            return ReturnType.ERROR, None

    def write(self, volts, sin_term=(0.0, 0.0, 0.0), cos_term=(0.0, 0.0, 0.0)):
        """
        Command the voltages of D, E, F [V] (ACTIVE only; INACTIVE sends a heartbeat).

        Motor i is driven at ``volts[i] + sin_term[i] sin(theta_i) + cos_term[i]
        cos(theta_i)``; a board that cannot apply the angle-locked terms
        (``info.angle_terms`` false) gets ``volts`` alone.
        """
        zero = (0.0, 0.0, 0.0)
        if self.state is BackendState.INACTIVE:
            volts, sin_term, cos_term = zero, zero, zero
        elif self.state is not BackendState.ACTIVE:
            return ReturnType.ERROR
        try:
            self._write(volts, sin_term, cos_term)
        except HardwareError as exc:
            self.on_error(str(exc))
            return ReturnType.ERROR
        return ReturnType.OK
