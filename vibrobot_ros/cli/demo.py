"""
``vibrobot demo``: the main job -- the whole suite runs the paper's Sec. 8 path, recorded.

Starts the recorder, the simulator, the driver and the planner as separate
processes (as on a robot: a crash of one node cannot take the recording with
it, and the simulator's integration loop shares no interpreter lock with the
others), sends the path to the planner's ``follow_path`` action, prints
progress once a second, and writes a new output folder (:data:`OUTPUTS`).

Every argument is checked before anything starts: the output folder must be
new or empty, the domain id valid for Fast DDS, the path no longer than
``--max-path-length`` and able to finish within ``--timeout``.

Exit status 0 only when the goal succeeded: the planner's result (program
done, final pose within its tolerances) and every segment's end pose within
the same tolerances of the segment's target; 1 otherwise, naming what failed
(a segment, the final pose, a board fault, a node that exited, the timeout).
Ctrl-C (or SIGTERM) cancels the path, stops the nodes and still writes the
recording (an empty bag if the recorder had not started yet), the summary
(``cancelled: true``) and the plots; a second Ctrl-C skips the plots.
Status 130 then.
"""

import datetime
import glob
import json
import math
import os
import re
import shutil
import signal
import sys
import time

import yaml

from .processes import check_domain_id, node_environment, ProcessGroup
from .view import add_view_arguments, start_view
from ..params import BOARD_SECTION, PARAMETER_SCHEMA
from ..planning.limits import check_path_length, check_plan_size, MAX_PATH_LENGTH_M

__all__ = ['DESCRIPTION', 'GOAL_TOLERANCE_M', 'GOAL_TOLERANCE_RAD', 'OUTPUTS', 'add_parser',
           'run', 'write_params']

DEFAULT_PATH = 'paper_path.yaml'
PROGRESS_PERIOD_S = 1.0
#: The demo's simulator publishes odom and joint_states at 500 Hz (about three samples
#: per motor revolution: the zooms of odometry.png) and leg_forces at 100 Hz (the plot
#: folds them by the motor angle into one revolution); the nodes' defaults are 50 Hz.
DEMO_PUBLISH_RATE_HZ = 500.0
DEMO_LEG_FORCES_RATE_HZ = 100.0
#: The planner's tolerances, passed to it, and applied to every segment's end as well.
GOAL_TOLERANCE_M = 2e-6
GOAL_TOLERANCE_RAD = 2e-4
STARTUP_TIMEOUT_S = 90.0
#: After a cancel, how long to wait for the planner's result.
CANCEL_WAIT_S = 15.0

OUTPUTS = (
    ('recording/', 'a rosbag2 directory (MCAP) of every topic'),
    ('plots/', 'odometry.png (x, y, psi with zooms on single steps, Figs. 18-19), '
               'path_xy.png (achieved and planned path), leg_forces.png (one revolution, '
               'Fig. 13), motor_speeds.png, fig13_leg_friction.png (the first cycle from '
               'rest, from the physics core)'),
    ('summary.json', 'target and achieved per segment, the final pose against the target, '
                     'revolutions, duration, real-time factor, success and why (also printed '
                     'as a table)'),
    ('params.yaml', 'the parameters of the run (a ROS 2 parameter file)'),
    ('logs/', 'one log file per node'),
)

DESCRIPTION = (
    'The main job: the recorder, simulator, driver and planner run as separate processes; '
    "the path (default: the paper's Sec. 8 path) goes to the planner's follow_path action "
    'and the board runs it as one program. It prints progress once a second and a table '
    'at the end, and writes a new output folder:\n\n'
    + '\n'.join(f'  {name:<13} {what}' for name, what in OUTPUTS)
    + '\n\nCtrl-C cancels the path and still writes the recording, the summary and the '
      'plots (a second Ctrl-C skips the plots).')


def add_parser(subparsers, common):
    """Register ``vibrobot demo``."""
    p = subparsers.add_parser(
        'demo', parents=[common],
        help='run simulator, driver and planner on the Sec. 8 path; record and plot it',
        description=DESCRIPTION)
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='output folder, new or empty (default: a new demo_YYYYMMDD-HHMMSS '
                        'folder here)')
    p.add_argument('--path', metavar='FILE', default=None,
                   help=f'path file (default: the shipped config/{DEFAULT_PATH})')
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help="ROS_DOMAIN_ID for all processes, 0-232 (default: the environment's)")
    p.add_argument('--real-time-factor', type=float, default=1.0, metavar='F',
                   help='simulator pacing: 1 = wall clock (default), larger = faster')
    p.add_argument('--timeout', type=float, default=600.0, metavar='S',
                   help='cancel the path after this many seconds of wall time (default 600)')
    p.add_argument('--world', metavar='FILE', default=None,
                   help='world file (e.g. config/three_robots.yaml): every platform in it runs '
                        'the path from its own start pose at once; one recording, an x-y plot '
                        'of every path (plots/world_xy.png); status 1 if any goal fails')
    p.add_argument('--max-path-length', type=float, default=MAX_PATH_LENGTH_M, metavar='M',
                   help='refuse paths whose translations add up to more (default '
                        f'{MAX_PATH_LENGTH_M:g} m)')
    add_view_arguments(p)
    p.set_defaults(run=run)
    return p


def _config_file(name):
    from ..params import default_config_path
    return os.path.join(os.path.dirname(default_config_path()), name)


def write_params(path, params, board_config=None):
    """Write ``params`` (and the board's settings) as a ROS 2 parameter file for every node."""
    values = {k: float(v) for k, v in params.as_dict().items() if k in PARAMETER_SCHEMA}
    if board_config is not None:
        values[BOARD_SECTION] = {k: float(v) for k, v in board_config.as_dict().items()}
    with open(path, 'w', encoding='utf-8') as f:
        f.write('# Parameters of this demo run (ROS 2 parameter file).\n')
        yaml.safe_dump({'/**': {'ros__parameters': values}}, f, sort_keys=True)


def _out_dir(requested):
    if requested:
        return requested
    return datetime.datetime.now().strftime('demo_%Y%m%d-%H%M%S')


def _check_output(out):
    """Refuse an output that is a file or a folder with anything in it (ValueError)."""
    if os.path.exists(out):
        if not os.path.isdir(out):
            raise ValueError(f'-o {out}: exists and is not a folder')
        held = sorted(os.listdir(out))
        if held:
            shown = ', '.join(held[:4]) + (', ...' if len(held) > 4 else '')
            raise ValueError(f'-o {out}: the folder is not empty ({shown}); the demo writes '
                             'only into a new or empty folder')


def _check_args(args):
    if not math.isfinite(args.real_time_factor) or args.real_time_factor <= 0.0:
        raise ValueError(f'--real-time-factor {args.real_time_factor!r}: must be > 0')
    if not math.isfinite(args.timeout) or args.timeout <= 0.0:
        raise ValueError(f'--timeout {args.timeout!r}: must be a number of seconds > 0')


def _micro(text):
    """One spelling of micrometres in what the nodes say: ``µm``."""
    return re.sub(r'(?<=[\d\s(])um\b', 'µm', text)


def run(args, params):
    """Run the demo; return 0 on success, 1 if not, 130 if interrupted (2: bad input)."""
    from ..nodes.planner import PLANNER_SPEED_MARGIN
    from ..planning import load_path, plan_path
    # Everything is checked before anything is created or started.
    _check_args(args)
    domain_id = check_domain_id(args.domain_id)
    path_file = args.path or _config_file(DEFAULT_PATH)
    segments, options = load_path(path_file)
    if args.world:
        return _signals_around(lambda interrupted, phase: _world_demo(
            args, params, segments, options, path_file, domain_id, interrupted, phase))
    max_step = float(options.get('max_step', 0.0) or 0.0)
    check_path_length(params, segments, PLANNER_SPEED_MARGIN, args.max_path_length,
                      source=path_file)
    plan = plan_path(params, segments, max_step=max_step, margin=PLANNER_SPEED_MARGIN)
    seconds = check_plan_size(params, segments, plan, PLANNER_SPEED_MARGIN, source=path_file)
    if seconds / args.real_time_factor > args.timeout:
        raise ValueError(f'{path_file}: the path needs at least {seconds:.4g} s of platform '
                         f'time ({seconds / args.real_time_factor:.4g} s at --real-time-factor '
                         f'{args.real_time_factor:g}), more than --timeout {args.timeout:g} s')
    out = os.path.abspath(_out_dir(args.output))
    _check_output(out)

    def demo(interrupted, phase):
        os.makedirs(out, exist_ok=True)
        return _demo(args, params, segments, plan, max_step, seconds, path_file, out,
                     domain_id, interrupted, phase)
    return _signals_around(demo)


def _world_demo(*args):
    from .demo_world import run_world
    return run_world(*args)


def _signals_around(demo):
    """Run ``demo(interrupted, phase)`` with SIGINT/SIGTERM recorded (a Ctrl-C cancels)."""
    interrupted = []
    phase = {'plotting': False}

    def on_signal(signum, frame):
        interrupted.append(signum)
        if phase['plotting']:
            raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return demo(interrupted, phase)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def _demo(args, params, segments, plan, max_step, seconds, path_file, out, domain_id,
          interrupted, phase):
    from ..nodes.planner import PLANNER_SPEED_MARGIN
    params_file = os.path.join(out, 'params.yaml')
    write_params(params_file, params, args.board_config)
    print(f'vibrobot demo: {len(segments)} segments from {path_file}: {plan.total_cycles} '
          f'steps planned (at least {seconds:.1f} s of platform time); output {out}',
          flush=True)
    print(f'  speed margin {PLANNER_SPEED_MARGIN * 100:g} % below omega_tip / omega_hop: the '
          f"planner's (the board's {args.board_config.speed_margin * 100:g} % plus headroom for "
          "its speed loop; vibrobot inverse and reproduce use the board's)", flush=True)
    for note in plan.notes:
        print(f'  re-planned: {note}', flush=True)

    env = node_environment(domain_id)
    group = ProcessGroup(os.path.join(out, 'logs'), env)
    recording = os.path.join(out, 'recording')
    outcome, failure, cancelled = None, None, False
    wall0 = time.monotonic()
    try:
        print(f'starting the recorder, simulator, driver and planner (ROS_DOMAIN_ID '
              f'{env.get("ROS_DOMAIN_ID", "0")}, logs in {group.log_dir}) ...',
              flush=True)
        group.start('recorder', 'vibrobot_ros.cli', ['record', '-o', recording])
        common = ['--params-file', params_file]
        group.start_node('simulator', common + [
            '-p', f'real_time_factor:={args.real_time_factor}',
            '-p', f'publish_rate_hz:={DEMO_PUBLISH_RATE_HZ}',
            '-p', f'leg_forces_rate_hz:={DEMO_LEG_FORCES_RATE_HZ}',
            # the instantaneous twist: the odometry plot marks the samples at rest (stuck)
            '-p', 'odom_twist_window_s:=0.0',
            '-p', 'publish_clock:=false'])   # no node here runs on sim time; odom has it
        group.start_node('driver', common)
        group.start_node('planner', common + [
            '-p', f'speed_margin:={PLANNER_SPEED_MARGIN}',
            '-p', f'goal_tolerance_m:={GOAL_TOLERANCE_M}',
            '-p', f'goal_tolerance_rad:={GOAL_TOLERANCE_RAD}'])
        start_view(group, args)
        outcome, failure, cancelled = _run_goal(env, group, segments, plan, max_step, args,
                                                interrupted)
    except KeyboardInterrupt:
        cancelled = True
    except Exception as exc:  # noqa: BLE001 -- named in the summary; the nodes are stopped
        failure = f'{type(exc).__name__}: {exc}'
    finally:
        if interrupted:
            print('vibrobot demo: interrupted: stopping the nodes', file=sys.stderr, flush=True)
        # Nodes first (their last messages are recorded), the recorder last.
        for name in ('view', 'planner', 'driver', 'simulator'):
            group.stop(name)
        group.stop('recorder')
        group.stop()
    wall = time.monotonic() - wall0
    empty = _ensure_recording(recording)
    report = _summary(segments, plan, outcome, failure, cancelled or bool(interrupted), wall,
                      args.board_config)
    if empty:
        report['notes'].append('the recording is empty: stopped before the recorder started')
    return _write_outputs(out, report, interrupted, params, phase, segments, plan)


def _run_goal(env, group, segments, plan, max_step, args, interrupted):
    """Send the path to follow_path and follow it; return (outcome, failure, cancelled)."""
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',)})
    if 'ROS_DOMAIN_ID' in env:
        os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    from ._demo_client import DemoClient, StartupError
    t0 = time.monotonic()
    client = DemoClient(segments, max_step)
    failure, cancelled, cancel_at, total = None, False, None, None
    try:
        try:
            client.wait_ready(group, STARTUP_TIMEOUT_S, interrupted)
        except StartupError as exc:
            return client.outcome(), str(exc), False
        except KeyboardInterrupt:
            return client.outcome(), None, True
        print(f'nodes ready after {time.monotonic() - t0:.1f} s; sending the path', flush=True)
        start_wall = time.monotonic()
        client.send_goal()
        last_print = -math.inf
        while not client.finished:
            client.spin(0.05)
            dead = group.exited()
            if dead:
                failure = group.describe_exit(*dead[0])
                break
            if interrupted and not cancelled:
                print('\nvibrobot demo: interrupted: cancelling the path', flush=True)
                client.cancel()
                cancelled, cancel_at = True, time.monotonic()
            if time.monotonic() - start_wall > args.timeout and not cancelled:
                print(f'\nvibrobot demo: timeout after {args.timeout:g} s: cancelling',
                      flush=True)
                failure = f'timeout: cancelled after {args.timeout:g} s (--timeout)'
                client.cancel()
                cancelled, cancel_at = True, time.monotonic()
            if cancel_at is not None and (len(interrupted) > 1 or
                                          time.monotonic() - cancel_at > CANCEL_WAIT_S):
                break   # a second Ctrl-C, or no result after the cancel: stop waiting
            fb = client.feedback
            if fb is not None and fb.cycles_total != total:
                _print_program(fb.cycles_total, total, plan.total_cycles)
                total = fb.cycles_total
            if time.monotonic() - last_print >= PROGRESS_PERIOD_S:
                last_print = time.monotonic()
                print(client.progress_line(len(segments)), flush=True)
        return client.outcome(), failure, cancelled
    finally:
        client.close()


def _print_program(revolutions, before, steps):
    if before is None:
        print(f'program: {revolutions} motor revolutions on the board for the {steps} steps '
              f"planned ({revolutions - steps:+d}: each block's synchronous start, spin-up "
              'and stop, measured on the board model)', flush=True)
    else:
        print(f'program: now {revolutions} motor revolutions ({revolutions - before:+d}: '
              're-planned by the planner)', flush=True)


def _ensure_recording(recording):
    """
    Leave a readable bag at ``recording``; return True if an empty one had to be written.

    The recorder writes its bag once it runs; stopped before that (Ctrl-C in the
    first seconds) it leaves none, or a folder without an .mcap file.
    """
    if glob.glob(os.path.join(recording, '*.mcap')):
        return False
    if os.path.isdir(recording):
        shutil.rmtree(recording)   # the recorder's own start, with no file in it
    from ..recording.bag_writer import BagWriter
    BagWriter(recording, custom_data={
        'recorded_by': 'vibrobot demo', 'note': 'stopped before the recorder started'}).close()
    return True


def _pose_dict(pose):
    if pose is None:
        return None
    return {'x_m': float(pose[0]), 'y_m': float(pose[1]), 'psi_rad': float(pose[2])}


def _summary(segments, plan, outcome, failure, cancelled, wall, board_config):
    """Return the summary (a JSON-ready dict) of whatever the run got to."""
    from ..nodes.planner import PLANNER_SPEED_MARGIN
    from ..planning import pose_error
    from ..planning.programs import segment_targets
    outcome = outcome or {'start': None, 'ends': [None] * len(segments), 'final': None,
                          'success': None, 'message': '', 'revolutions_done': 0,
                          'revolutions_total': None, 'sim_duration_s': 0.0,
                          'wall_duration_s': 0.0}
    # The demo's simulator starts at rest at the origin (its default initial_pose).
    start = outcome['start'] or (0.0, 0.0, 0.0)
    targets = segment_targets(plan.segments, start)
    rows, seg_start = [], start
    for i, (seg, sp) in enumerate(zip(segments, plan.segments)):
        end = outcome['ends'][i] if i < len(outcome['ends']) else None
        achieved = err_m = err_rad = None
        if end is not None:
            if seg.kind == 'translate':
                heading = seg_start[2] + seg.direction
                achieved = ((end[0] - seg_start[0]) * math.cos(heading)
                            + (end[1] - seg_start[1]) * math.sin(heading))
            else:
                achieved = end[2] - seg_start[2]
            err_m = pose_error('translate', end, targets[i])
            err_rad = pose_error('rotate', end, targets[i])
            seg_start = end
        rows.append({
            'kind': seg.kind, 'target': seg.distance if seg.kind == 'translate' else seg.angle,
            'achieved': achieved, 'target_pose': _pose_dict(targets[i]),
            'end_pose': _pose_dict(end), 'end_error_m': err_m, 'end_error_rad': err_rad,
            'within_tolerance': (err_m is not None and err_m <= GOAL_TOLERANCE_M
                                 and err_rad <= GOAL_TOLERANCE_RAD),
            'steps': int(sp.steps), 'step_size': float(sp.step_size), 'notes': list(sp.notes)})
    target = targets[-1] if targets else start
    final = outcome['final']
    final_m = pose_error('translate', final, target) if final is not None else None
    final_rad = pose_error('rotate', final, target) if final is not None else None
    sim, goal_wall = outcome['sim_duration_s'], outcome['wall_duration_s']
    success, message = _verdict(rows, outcome, failure, cancelled, final_m, final_rad,
                                plan.notes)
    return {
        'segments': rows,
        'success': success,
        'message': message,
        'cancelled': bool(cancelled),
        'planner_success': outcome['success'],
        'planner_message': _micro(outcome['message']),
        'start_pose': _pose_dict(outcome['start']),
        'final_pose': _pose_dict(final),
        'target_pose': _pose_dict(target),
        'final_error_m': final_m,
        'final_error_rad': final_rad,
        'error_m': final_m,
        'error_rad': final_rad,
        'tolerance_m': GOAL_TOLERANCE_M,
        'tolerance_rad': GOAL_TOLERANCE_RAD,
        'speed_margin': PLANNER_SPEED_MARGIN,
        'board_speed_margin': float(board_config.speed_margin),
        'steps_planned': int(plan.total_cycles),
        'revolutions_done': outcome['revolutions_done'],
        'revolutions_total': outcome['revolutions_total'],
        'cycles': outcome['revolutions_done'],
        'sim_duration_s': sim,
        'wall_duration_s': goal_wall,
        'total_wall_s': wall,
        'real_time_factor': sim / goal_wall if goal_wall > 0 and sim else None,
        'notes': list(plan.notes),
    }


def _tol_text():
    return f'{GOAL_TOLERANCE_M * 1e6:g} µm / {GOAL_TOLERANCE_RAD * 1e3:g} mrad'


def _verdict(rows, outcome, failure, cancelled, final_m, final_rad, notes=()):
    """Return (success, message): success only if nothing failed; the message says what did."""
    planner = _micro(outcome['message'])
    appended = f' ({"; ".join(notes)})'
    if notes and planner.endswith(appended):   # the notes were printed at the start
        planner = planner[:-len(appended)] + ' (re-planned: see the notes)'

    if failure:
        return False, _micro(failure)
    if cancelled:
        return False, 'cancelled (interrupted)' + (f'; planner: {planner}' if planner else '')
    if outcome['success'] is None:
        return False, 'no result from the planner'
    if not outcome['success']:
        return False, f'the planner reports failure: {planner}'
    for i, row in enumerate(rows):
        if not row['within_tolerance']:
            if row['end_error_m'] is None:
                return False, f'segment {i + 1}: no pose at rest at its end'
            return False, (f'segment {i + 1} ({row["kind"]}) ended '
                           f'{row["end_error_m"] * 1e6:.3f} µm / '
                           f'{row["end_error_rad"] * 1e3:.4f} mrad from its target, beyond '
                           f'{_tol_text()}')
    if final_m is None or final_m > GOAL_TOLERANCE_M or final_rad > GOAL_TOLERANCE_RAD:
        return False, 'the final pose is beyond ' + _tol_text()
    return True, planner


def _dump_json(path, data):
    def clean(value):
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(clean(data), f, indent=2, allow_nan=False, ensure_ascii=False)
    os.replace(tmp, path)


def _write_outputs(out, report, interrupted, params, phase, segments, plan):
    recording = os.path.join(out, 'recording')
    summary_path = os.path.join(out, 'summary.json')
    _dump_json(summary_path, report)     # first: it survives a Ctrl-C while plotting
    print(_format_table(report))
    written = []
    if len(interrupted) > 1:
        print('vibrobot demo: plots skipped (interrupted twice)', file=sys.stderr)
    else:
        phase['plotting'] = True
        try:
            written = _plots(out, report, params)
        except KeyboardInterrupt:
            print('vibrobot demo: plots interrupted', file=sys.stderr)
        except Exception as exc:  # noqa: BLE001 -- the recording and summary still count
            print(f'vibrobot demo: plots not written: {exc}', file=sys.stderr)
        finally:
            phase['plotting'] = False
    for path in written:
        print(f'wrote {path}')
    print(f'wrote {summary_path}\nrecording: {recording}')
    if interrupted:
        return 130
    if not report['success']:
        print(f'vibrobot demo: FAILED: {report["message"]}', file=sys.stderr)
        return 1
    return 0


def _plots(out, report, params):
    from ..plotting.recording import plot_recording
    from ..reproduce import reproduce
    plots = os.path.join(out, 'plots')
    waypoints = [(p['x_m'], p['y_m'], p['psi_rad'])
                 for p in (s['target_pose'] for s in report['segments'])]
    written = list(plot_recording(os.path.join(out, 'recording'), plots,
                                  mu=params.platform.mu, waypoints=waypoints))
    # Fig. 13 as the paper draws it, the first cycle from rest at 9400 rpm, from the
    # physics core (the recording's leg_forces.png folds the steady cycles of the run).

    def keep(text):
        if text.startswith('wrote '):
            written.append(text.split()[1])
    reproduce(params, plots, only=['13'], log=keep)
    return written


def _number(value, scale, fmt):
    return '-' if value is None else format(value * scale, fmt)


def _format_table(report):
    rows = [('#', 'kind', 'target', 'achieved', 'error', 'end pose to target', 'steps',
             'step size', '')]
    for i, s in enumerate(report['segments']):
        unit, scale = ('µm', 1e6) if s['kind'] == 'translate' else ('mrad', 1e3)
        err = None if s['achieved'] is None else s['achieved'] - s['target']
        end = ('-' if s['end_error_m'] is None else
               f'{s["end_error_m"] * 1e6:.3f} µm, {s["end_error_rad"] * 1e3:.4f} mrad')
        rows.append((str(i + 1), s['kind'], f'{s["target"] * scale:.3f} {unit}',
                     f'{_number(s["achieved"], scale, ".3f")} {unit}',
                     f'{_number(err, scale, "+.3f")} {unit}', end, str(s['steps']),
                     f'{s["step_size"] * scale:.4g} {unit}',
                     'ok' if s['within_tolerance'] else 'OUT'))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    p, q = report['final_pose'], report['target_pose']
    if p is None:
        lines.append('final pose: none (no pose from odom)')
    else:
        lines.append(f'final pose: x {p["x_m"] * 1e6:.3f} µm, y {p["y_m"] * 1e6:.3f} µm, '
                     f'psi {p["psi_rad"] * 1e3:.4f} mrad; target x {q["x_m"] * 1e6:.3f} µm, '
                     f'y {q["y_m"] * 1e6:.3f} µm, psi {q["psi_rad"] * 1e3:.4f} mrad; error '
                     f'{report["final_error_m"] * 1e6:.3f} µm, '
                     f'{report["final_error_rad"] * 1e3:.4f} mrad (tolerance {_tol_text()})')
    total = report['revolutions_total']
    lines.append(f'revolutions {report["revolutions_done"]}/{"-" if total is None else total} '
                 f'(for {report["steps_planned"]} steps planned); sim time '
                 f'{report["sim_duration_s"]:.3f} s in {report["wall_duration_s"]:.1f} s wall'
                 + (f' (real-time factor {report["real_time_factor"]:.2f})'
                    if report['real_time_factor'] else '')
                 + f'; {report["total_wall_s"]:.1f} s in all')
    lines.append(f'{"success" if report["success"] else "FAILED"}: {report["message"]}')
    return '\n'.join(lines)
