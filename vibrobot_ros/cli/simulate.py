"""
``vibrobot simulate``: run the 3-DOF platform from rest and summarise the motion.

Motors are driven either as ideal speed sources (``--motor D=RPM``, the
input of the paper's Sec. 7.2 examples) or by voltage through the DC motor
model (``--voltage D=V``, Eq. 10-11).  Signs give the sense of rotation:
D=-10218 F=10218 translates along +x.

JSON keys (stable; other tools script against them): ``x_m, y_m, psi_rad``
(final pose), ``cycles`` (revolutions of the fastest motor), ``step_m``
(mean net displacement per cycle over the last half of the run),
``step_rad`` (rotation per cycle), ``direction_deg``, ``mode`` (static,
closed_orbit, locomotion, tipping), ``events`` (count by kind), ``tipped``,
``final_state``, ``wall_time_s``, ``real_time_factor``.

Bounded inputs: a speed beyond :func:`speed_limit` (the motor model's steady
speed at the ``--voltage`` limit, 10x V_nominal: about 20x omega_tip) means
nothing in this model and is refused, as is a run of more than
:data:`MAX_REVOLUTIONS` revolutions.  The trajectory holds at most
:data:`MAX_SAMPLES` samples: without ``--sample-dt`` a long run is sampled
more coarsely, and a ``--sample-dt`` that would give more is refused, so a
run's samples stay below ~150 MB (the core allocates them all up front).
"""

import json
import math
import sys

import numpy as np

from ..physics.model import MOTOR_NAMES
from ..physics.simulation import simulate

__all__ = ['add_parser', 'classify_run', 'parse_motor_values', 'run']

RPM = 2.0 * math.pi / 60.0
MAX_DURATION_S = 3600.0
CLOSED_ORBIT_TOL = 1e-4
#: ``--voltage`` limit, in units of V_nominal.
VOLTAGE_LIMIT_FACTOR = 10.0
#: Largest number of trajectory samples (14 floats each in the core, and the copies: ~150 MB).
MAX_SAMPLES = 1_000_000
#: Largest run in revolutions of the fastest motor: the core records the pose at each
#: revolution in a buffer of this size (``PlatformSimulator(cycle_capacity=...)``), and
#: the step per cycle is computed from it.
MAX_REVOLUTIONS = 1 << 20


def _assignment(text):
    if '=' not in text:
        raise ValueError(f'expected MOTOR=VALUE (MOTOR one of D, E, F), got {text!r}')
    name, _, value = text.partition('=')
    return name.strip().upper(), value.strip()


def parse_motor_values(items, option):
    """Parse repeated ``MOTOR=VALUE`` options into a length-3 array (D, E, F)."""
    out = np.zeros(3)
    seen = set()
    for item in items or ():
        try:
            name, raw = _assignment(item)
        except ValueError as exc:
            raise ValueError(f'{option}: {exc}') from None
        if name not in MOTOR_NAMES:
            raise ValueError(f'{option} {item!r}: unknown motor {name!r}; motors are D, E, F')
        if name in seen:
            raise ValueError(f'{option}: motor {name} given twice')
        seen.add(name)
        try:
            value = float(raw)
        except ValueError:
            raise ValueError(f'{option} {item!r}: {raw!r} is not a number') from None
        if not math.isfinite(value):
            raise ValueError(f'{option} {item!r}: value must be finite')
        out[MOTOR_NAMES.index(name)] = value
    return out


def add_parser(subparsers, common):
    """Register ``vibrobot simulate``."""
    p = subparsers.add_parser(
        'simulate', parents=[common],
        help='run the 3-DOF platform simulation from rest',
        description='Run the platform from rest with ideal motor speeds (--motor) or '
                    'motor voltages (--voltage) and report the motion.')
    drive = p.add_mutually_exclusive_group(required=True)
    drive.add_argument('--motor', action='append', metavar='M=RPM',
                       help='ideal speed of motor D, E or F in rpm, signed by sense of '
                            'rotation (repeatable), e.g. --motor D=-10218 --motor F=10218')
    drive.add_argument('--voltage', action='append', metavar='M=V',
                       help='voltage of motor D, E or F (repeatable), through the DC motor '
                            'model of Eq. 10-11')
    p.add_argument('--phase', action='append', metavar='M=DEG', default=[],
                   help='initial angle of the eccentric mass of a motor, degrees (repeatable)')
    p.add_argument('--duration', type=float, required=True, metavar='S',
                   help='simulated time in seconds')
    p.add_argument('--sample-dt', type=float, default=None, metavar='S',
                   help='output sample interval (default: 64 per revolution, at most 1 ms)')
    p.add_argument('--steps-per-cycle', type=float, default=24, metavar='N',
                   help='integration steps per revolution of the fastest motor (default 24)')
    p.add_argument('--json', action='store_true', help='print a JSON summary')
    p.add_argument('--csv', metavar='FILE', help='write the sampled trajectory as CSV')
    p.add_argument('--plot', metavar='FILE.png', help='plot pose and motor speeds to a PNG')
    p.set_defaults(run=run)
    return p


def voltage_limit(params):
    """Largest ``--voltage`` magnitude [V]: :data:`VOLTAGE_LIMIT_FACTOR` x V_nominal."""
    return VOLTAGE_LIMIT_FACTOR * params.motor.V_nominal


def speed_limit(params):
    """
    Largest ``--motor`` speed magnitude [rad/s] the model can mean.

    The steady speed of the motor model (Eq. 11) at :func:`voltage_limit`:
    no voltage this command accepts drives a motor faster.  It lies far above
    omega_tip and omega_hop, so tipping and hopping stay reachable.
    """
    from ..physics.motor import steady_state_speed
    return abs(steady_state_speed(params.motor, voltage_limit(params)))


def _check_speeds(omega, items, params):
    limit = speed_limit(params)
    for i, w in enumerate(omega):
        if abs(w) > limit:
            from ..analysis.critical_speeds import omega_hop, omega_tip
            item = next((t for t in items if t.strip().upper().startswith(MOTOR_NAMES[i])),
                        f'{MOTOR_NAMES[i]}={w / RPM:g}')
            raise ValueError(
                f'--motor {item}: |speed| must be <= {limit / RPM:.0f} rpm, the steady speed '
                f'of the motor model (Eq. 11) at the --voltage limit '
                f'{voltage_limit(params):g} V (omega_tip is '
                f'{omega_tip(params.platform) / RPM:.0f} rpm, omega_hop '
                f'{omega_hop(params.platform) / RPM:.0f} rpm)')


def _check_size(duration, wmax, sample_dt, explicit):
    """Return the sample interval [s]; ValueError if the run is too large."""
    revolutions = duration * wmax / (2.0 * math.pi)
    if revolutions > MAX_REVOLUTIONS:
        raise ValueError(
            f'--duration {duration:g} s at {wmax / RPM:.0f} rpm is {revolutions:.3g} '
            f'revolutions; at most {MAX_REVOLUTIONS} (the core records the pose at each '
            f'revolution): shorten --duration to {MAX_REVOLUTIONS / revolutions * duration:.4g} '
            's or less')
    if sample_dt is None:
        sample_dt = min(1e-3, 2.0 * math.pi / (64.0 * wmax)) if wmax > 0 else 1e-3
        return max(sample_dt, duration / (MAX_SAMPLES - 2))
    if duration / sample_dt > MAX_SAMPLES - 2 and explicit:
        raise ValueError(f'--sample-dt {sample_dt:g} s gives {duration / sample_dt:.3g} '
                         f'samples; at most {MAX_SAMPLES} (use --sample-dt '
                         f'{duration / (MAX_SAMPLES - 2):.3g} or more)')
    return sample_dt


def classify_run(result, leg_radius):
    """Operating mode of a finished run: static, closed_orbit, locomotion or tipping."""
    if result.tipped:
        return 'tipping'
    if result.event_counts.get('slip', 0) == 0 and result.event_counts.get('reverse', 0) == 0:
        return 'static'
    half = result.t >= result.duration_s / 2
    pose = result.pose[half] if np.any(half) else result.pose
    excursion = max(np.ptp(pose[:, 0]), np.ptp(pose[:, 1]), np.ptp(pose[:, 2]) * leg_radius)
    step_m, _, step_rad = result.mean_step()
    net = max(step_m, abs(step_rad) * leg_radius)
    # Net motion below 1e-4 of the oscillation is a closed orbit: the integrator's own
    # error is ~1e-6 of the excursion per cycle at 24 steps per revolution, and the
    # step x_total grows continuously from zero at omega_c, so no threshold is exact.
    if excursion == 0.0 or net <= CLOSED_ORBIT_TOL * excursion:
        return 'closed_orbit'
    return 'locomotion'


def summarise(result, params):
    """JSON-ready summary of a run (the CLI contract)."""
    step_m, direction, step_rad = result.mean_step()
    x, y, psi = (float(v) for v in result.pose[-1])
    return {
        'x_m': x, 'y_m': y, 'psi_rad': psi,
        'cycles': int(len(result.cycles)),
        'step_m': float(step_m),
        'step_rad': float(step_rad),
        'direction_deg': float(math.degrees(direction)),
        'mode': classify_run(result, params.platform.leg_radius),
        'events': dict(sorted(result.event_counts.items())),
        'tipped': bool(result.tipped),
        'final_state': result.final_state,
        'wall_time_s': float(result.wall_time_s),
        'real_time_factor': float(result.real_time_factor),
    }


def write_csv(path, result):
    """Write the sampled trajectory (SI units) as CSV."""
    cols = ['t_s', 'x_m', 'y_m', 'psi_rad', 'vx_m_s', 'vy_m_s', 'wz_rad_s']
    cols += [f'theta_{m}_rad' for m in MOTOR_NAMES] + [f'omega_{m}_rad_s' for m in MOTOR_NAMES]
    data = np.column_stack([result.t, result.pose, result.twist, result.motor_angle,
                            result.motor_speed])
    try:
        np.savetxt(path, data, delimiter=',', header=','.join(cols), comments='', fmt='%.17g')
    except OSError as exc:
        raise ValueError(f'--csv {path}: {exc.strerror}') from None


def write_plot(path, result, title):
    """Plot x, y, psi and the motor speeds against time (headless)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(result.t, result.pose[:, 0] * 1e6, label='x')
    axes[0].plot(result.t, result.pose[:, 1] * 1e6, label='y')
    axes[0].set_ylabel('position [µm]')
    axes[0].legend()
    axes[1].plot(result.t, result.pose[:, 2] * 1e3, color='tab:green')
    axes[1].set_ylabel('heading ψ [mrad]')
    for i, name in enumerate(MOTOR_NAMES):
        axes[2].plot(result.t, result.motor_speed[:, i] / RPM, label=f'motor {name}')
    axes[2].set_ylabel('motor speed [rpm]')
    axes[2].set_xlabel('time [s]')
    axes[2].legend()
    fig.suptitle(title)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise ValueError(f'--plot {path}: {exc.strerror}') from None
    finally:
        plt.close(fig)


def run(args, params):
    """Run ``vibrobot simulate``."""
    if not (math.isfinite(args.duration) and 0.0 < args.duration <= MAX_DURATION_S):
        raise ValueError(f'--duration must be in (0, {MAX_DURATION_S:g}] s, got {args.duration!r}')
    if args.sample_dt is not None and not (math.isfinite(args.sample_dt)
                                           and 0.0 < args.sample_dt <= args.duration):
        raise ValueError(f'--sample-dt must be in (0, duration], got {args.sample_dt!r}')
    if not (math.isfinite(args.steps_per_cycle) and 8 <= args.steps_per_cycle <= 4096):
        raise ValueError(f'--steps-per-cycle must be in [8, 4096], got {args.steps_per_cycle!r}')
    phases = np.radians(parse_motor_values(args.phase, '--phase'))
    # Every bound is checked here, before the core allocates the samples or integrates.
    if args.motor:
        omega = parse_motor_values(args.motor, '--motor') * RPM
        _check_speeds(omega, args.motor, params)
        wmax = float(np.max(np.abs(omega)))
    else:
        volts = parse_motor_values(args.voltage, '--voltage')
        limit = voltage_limit(params)
        if np.any(np.abs(volts) > limit):
            raise ValueError(f'--voltage: |V| must be <= {limit:g} V '
                             f'({VOLTAGE_LIMIT_FACTOR:g}x V_nominal)')
        from ..physics.motor import steady_state_speed
        wmax = max(abs(steady_state_speed(params.motor, v)) for v in volts)
    sample_dt = _check_size(args.duration, wmax, args.sample_dt, args.sample_dt is not None)
    if args.motor:
        result = simulate(params, args.duration, omega=omega, phase=phases,
                          sample_dt=sample_dt, steps_per_cycle=args.steps_per_cycle)
        title = 'ideal speeds ' + ', '.join(args.motor) + ' rpm'
    else:
        result = simulate(params, args.duration, voltage=volts, phase=phases,
                          sample_dt=sample_dt, steps_per_cycle=args.steps_per_cycle)
        title = 'voltages ' + ', '.join(args.voltage) + ' V'
    summary = summarise(result, params)
    if args.csv:
        write_csv(args.csv, result)
    if args.plot:
        write_plot(args.plot, result, title)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        print(f'{title}, {args.duration:g} s simulated in {summary["wall_time_s"]:.3f} s '
              f'({summary["real_time_factor"]:.1f}x real time)')
        print(f'final pose    x = {summary["x_m"] * 1e6:.4f} µm  y = {summary["y_m"] * 1e6:.4f} µm'
              f'  psi = {summary["psi_rad"] * 1e3:.5f} mrad')
        print(f'mode          {summary["mode"]} (final state {summary["final_state"]})')
        print(f'step/cycle    {summary["step_m"] * 1e6:.6f} µm at '
              f'{summary["direction_deg"]:.2f} deg, {summary["step_rad"] * 1e3:.6f} mrad '
              f'over {summary["cycles"]} cycles')
        events = ', '.join(f'{k} {v}' for k, v in summary['events'].items()) or 'none'
        print(f'events        {events}')
        if summary['tipped']:
            print('the platform TIPPED (a leg lost contact); the motion stops there')
    return 0
