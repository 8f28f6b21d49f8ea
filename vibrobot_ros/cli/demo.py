"""
``vibrobot demo``: the main job -- the whole suite runs the paper's Sec. 8 path, recorded.

Starts the recorder, the simulator, the driver and the planner as separate
processes (the way they run on a robot: a crash of one node cannot take the
recording with it, and the simulator's integration loop does not share a
Python interpreter lock with the others), sends the path to the planner's
``/follow_path`` action, prints progress, and writes into the output folder:

- ``recording/``: a rosbag2 directory (MCAP) of every topic;
- ``plots/``: x(t) with a zoom on single steps and psi(t) (Figs. 18-19),
  the leg forces (Fig. 13) and the motor speeds;
- ``summary.json``: target vs achieved per segment, steps, step size,
  duration, real-time factor and the final pose (also printed as a table);
- ``logs/``: one log file per node; ``params.yaml``: the parameters used.

Ctrl-C cancels the goal, stops the nodes and still finalizes the recording,
the plots and the summary of what was done.
"""

import datetime
import json
import math
import os
import signal
import sys
import time

import yaml

from .processes import node_environment, ProcessGroup
from ..params import BOARD_SECTION, PARAMETER_SCHEMA

__all__ = ['add_parser', 'run', 'write_params']

DEFAULT_PATH = 'paper_path.yaml'
PROGRESS_PERIOD_S = 1.0
#: The demo's simulator publishes odom and joint_states at 500 Hz (its plots show single
#: steps, ~170 a second, with three samples each) and leg_forces at 100 Hz; the nodes'
#: defaults are 50 Hz.
DEMO_PUBLISH_RATE_HZ = 500.0
DEMO_LEG_FORCES_RATE_HZ = 100.0
STARTUP_TIMEOUT_S = 90.0


def add_parser(subparsers, common):
    """Register ``vibrobot demo``."""
    p = subparsers.add_parser(
        'demo', parents=[common],
        help='run simulator, driver and planner on the Sec. 8 path; record and plot it',
        description=__doc__.split('\n\n')[1].replace('\n', ' '))
    p.add_argument('-o', '--output', metavar='DIR', default=None,
                   help='output folder (default: a new demo_YYYYMMDD-HHMMSS folder here)')
    p.add_argument('--path', metavar='FILE', default=None,
                   help=f'path file (default: the shipped config/{DEFAULT_PATH})')
    p.add_argument('--domain-id', type=int, default=None,
                   help="ROS_DOMAIN_ID for all processes (default: the environment's)")
    p.add_argument('--real-time-factor', type=float, default=1.0,
                   help='simulator pacing: 1 = wall clock (default), larger = faster')
    p.add_argument('--timeout', type=float, default=600.0,
                   help='give up after this many seconds of wall time (default 600)')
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


def run(args, params):
    """Run the demo; return 0 if the path ran to its end, 1 if not, 130 if interrupted."""
    from ..nodes.planner import PLANNER_SPEED_MARGIN
    from ..planning import load_path, plan_path
    if not math.isfinite(args.real_time_factor) or args.real_time_factor <= 0.0:
        raise ValueError(f'--real-time-factor {args.real_time_factor!r}: must be > 0')
    path_file = args.path or _config_file(DEFAULT_PATH)
    segments, options = load_path(path_file)
    max_step = float(options.get('max_step', 0.0) or 0.0)
    plan = plan_path(params, segments, max_step=max_step, margin=PLANNER_SPEED_MARGIN)
    out = os.path.abspath(_out_dir(args.output))
    if os.path.exists(os.path.join(out, 'recording')):
        raise ValueError(f'-o {out}: already holds a recording; choose a new folder')
    os.makedirs(out, exist_ok=True)
    params_file = os.path.join(out, 'params.yaml')
    write_params(params_file, params, args.board_config)
    print(f'vibrobot demo: {len(segments)} segments from {path_file}, '
          f'{plan.total_cycles} motor cycles planned; output {out}', flush=True)
    for note in _plan_notes(plan):
        print(f'  re-planned: {note}', flush=True)

    interrupted = []

    def on_signal(signum, frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    env = node_environment(args.domain_id)
    group = ProcessGroup(os.path.join(out, 'logs'), env)
    report = None
    try:
        group.start('recorder', 'vibrobot_ros.cli',
                    ['record', '-o', os.path.join(out, 'recording')])
        common = ['--params-file', params_file]
        group.start_node('simulator', common + [
            '-p', f'real_time_factor:={args.real_time_factor}',
            '-p', f'publish_rate_hz:={DEMO_PUBLISH_RATE_HZ}',
            '-p', f'leg_forces_rate_hz:={DEMO_LEG_FORCES_RATE_HZ}'])
        group.start_node('driver', common)
        group.start_node('planner', common)
        report = _run_goal(env, group, segments, plan, max_step, args.timeout, interrupted)
    finally:
        # Nodes first (their last messages are recorded), the recorder last.
        for name in ('planner', 'driver', 'simulator'):
            group.stop(name)
        group.stop('recorder')
        group.stop()
        for s, handler in old.items():
            signal.signal(s, handler)
    return _write_outputs(out, report, interrupted, params)


def _plan_notes(plan):
    return list(plan.notes)


def _run_goal(env, group, segments, plan, max_step, timeout, interrupted):
    """Send the path to /follow_path and follow it; return the data of the summary."""
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',)})
    if 'ROS_DOMAIN_ID' in env:
        os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']
    from ._demo_client import DemoClient
    client = DemoClient(segments, max_step)
    try:
        client.wait_ready(group, STARTUP_TIMEOUT_S, interrupted)
        start_wall = time.monotonic()
        client.send_goal()
        last_print = -math.inf
        cancelled = False
        while not client.finished:
            client.spin(0.05)
            dead = [(n, c) for n, c in group.exited()]
            if dead:
                raise RuntimeError(f'{dead[0][0]} exited with status {dead[0][1]} (see its '
                                   f'log {group.log_path(dead[0][0])})')
            if interrupted and not cancelled:
                print('\nvibrobot demo: interrupted: cancelling the path', flush=True)
                client.cancel()
                cancelled = True
            if time.monotonic() - start_wall > timeout:
                print(f'\nvibrobot demo: timeout after {timeout:g} s: cancelling', flush=True)
                client.cancel()
                cancelled = True
                timeout = math.inf
            if time.monotonic() - last_print >= PROGRESS_PERIOD_S:
                last_print = time.monotonic()
                print(client.progress_line(len(segments)), flush=True)
        report = client.report(plan, time.monotonic() - start_wall)
        report['cancelled'] = cancelled
        return report
    finally:
        client.close()


def _write_outputs(out, report, interrupted, params):
    recording = os.path.join(out, 'recording')
    written = []
    try:
        from ..plotting.recording import plot_recording
        written = plot_recording(recording, os.path.join(out, 'plots'))
        # /leg_forces is recorded at 100 Hz, under one sample per revolution: the
        # recording shows the envelope, and the physics core draws Fig. 13 itself (the
        # leg friction of the first cycle).  A faster topic would load the machine and
        # make the open-loop stops late.
        from ..reproduce import reproduce

        def keep(text):
            if text.startswith('wrote '):
                written.append(text.split()[1])
        reproduce(params, os.path.join(out, 'plots'), only=['13'], log=keep)
    except Exception as exc:  # noqa: BLE001 -- the recording and summary still count
        print(f'vibrobot demo: plots not written: {exc}', file=sys.stderr)
    if report is None:
        print(f'vibrobot demo: no result; recording in {recording}', file=sys.stderr)
        return 130 if interrupted else 1
    summary_path = os.path.join(out, 'summary.json')
    with open(summary_path, 'w', encoding='utf-8') as f:
        json.dump(report, f, indent=2)
    print(_format_table(report))
    for path in written:
        print(f'wrote {path}')
    print(f'wrote {summary_path}\nrecording: {recording}')
    if interrupted:
        return 130
    # 0 only when the planner says the goal succeeded: the program ran to its end and the
    # final pose is within its tolerances; otherwise 1, with the reason printed above.
    if not report['success']:
        print(f'vibrobot demo: the path did not succeed: {report["message"]}',
              file=sys.stderr)
        return 1
    return 0


def _format_table(report):
    rows = [('#', 'kind', 'target', 'achieved', 'error', 'steps', 'step size')]
    for i, s in enumerate(report['segments']):
        if s['kind'] == 'translate':
            unit, scale = 'um', 1e6
        else:
            unit, scale = 'mrad', 1e3
        err = (s['achieved'] - s['target']) * scale
        rows.append((str(i), s['kind'], f'{s["target"] * scale:.3f} {unit}',
                     f'{s["achieved"] * scale:.3f} {unit}', f'{err:+.3f} {unit}',
                     str(s['steps']), f'{s["step_size"] * scale:.4g} {unit}'))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ['  '.join(c.rjust(w) for c, w in zip(r, widths)) for r in rows]
    p, q = report['final_pose'], report['target_pose']
    lines.append(f'final pose: x {p["x_m"] * 1e6:.3f} um, y {p["y_m"] * 1e6:.3f} um, '
                 f'psi {p["psi_rad"] * 1e3:.4f} mrad; target x {q["x_m"] * 1e6:.3f} um, '
                 f'y {q["y_m"] * 1e6:.3f} um, psi {q["psi_rad"] * 1e3:.4f} mrad; error '
                 f'{report["final_error_m"] * 1e6:.3f} um, '
                 f'{report["final_error_rad"] * 1e3:.4f} mrad')
    lines.append(f'sim time {report["sim_duration_s"]:.3f} s in '
                 f'{report["wall_duration_s"]:.1f} s wall (real-time factor '
                 f'{report["real_time_factor"]:.2f}); '
                 f'{"success" if report["success"] else "FAILED"}: {report["message"]}')
    return '\n'.join(lines)
