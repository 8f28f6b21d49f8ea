"""
``vibrobot demo --world FILE``: every platform of a world runs the path at once, recorded.

The recorder, one simulator for the world (:mod:`vibrobot_ros.world`), and a driver and a
planner per platform in its namespace (:func:`.bringup.start_world`) run as processes;
each platform gets the path (default: the paper's Sec. 8 path) on its own
``/<name>/follow_path``: segments are in the body frame at the start, so each runs the
path shifted to its own start pose, planned with its own parameters (the world's
overrides, e.g. another mu).  Progress is printed once a second, one line per platform.

The output folder holds ``recording/`` (one bag with every namespace), ``summary.json``
(per platform: segments, final pose against the target, success; and the verdict),
``plots/world_xy.png`` (the table with the bases at the start and the end, and each
platform's path against its planned one), ``params*.yaml`` and ``logs/``.  Exit status 0
only when every platform's goal succeeded (as ``vibrobot demo`` judges one); 1 otherwise,
naming the platform and what failed; 130 after Ctrl-C (the path is cancelled, the
recording and the summary are still written).
"""

import math
import os
import sys
import time

from .bringup import start_world
from .demo import (_check_output, _dump_json, _ensure_recording, _format_table, _out_dir,
                   _summary, CANCEL_WAIT_S, GOAL_TOLERANCE_M, GOAL_TOLERANCE_RAD,
                   PROGRESS_PERIOD_S, STARTUP_TIMEOUT_S, write_params)
from .processes import node_environment, ProcessGroup
from .view import start_view

__all__ = ['WORLD_PUBLISH_RATE_HZ', 'run_world']

#: odom and joint_states of every platform [Hz of simulation time]: the x-y plot needs no
#: more, and three platforms at the single demo's 500 Hz would triple what is recorded.
WORLD_PUBLISH_RATE_HZ = 100.0


def run_world(args, params, segments, options, path_file, domain_id, interrupted, phase):
    """Run the world demo (arguments checked by the caller); return the exit status."""
    from ..nodes.planner import PLANNER_SPEED_MARGIN
    from ..planning import plan_path
    from ..planning.limits import check_path_length, check_plan_size
    from ..world import load_world
    world = load_world(args.world, base_config=params)
    max_step = float(options.get('max_step', 0.0) or 0.0)
    plans, longest = {}, 0.0
    for spec in world.platforms:
        where = f'{path_file} for {spec.name}'
        check_path_length(spec.params, segments, PLANNER_SPEED_MARGIN, args.max_path_length,
                          source=where)
        plans[spec.name] = plan_path(spec.params, segments, max_step=max_step,
                                     margin=PLANNER_SPEED_MARGIN)
        longest = max(longest, check_plan_size(spec.params, segments, plans[spec.name],
                                               PLANNER_SPEED_MARGIN, source=where))
    if longest / args.real_time_factor > args.timeout:
        raise ValueError(f'{path_file}: the path needs at least {longest:.4g} s of platform '
                         f'time, more than --timeout {args.timeout:g} s at '
                         f'--real-time-factor {args.real_time_factor:g}')
    out = os.path.abspath(_out_dir(args.output))
    _check_output(out)
    os.makedirs(out, exist_ok=True)
    params_file = os.path.join(out, 'params.yaml')
    write_params(params_file, params, args.board_config)
    names = world.names()
    print(f'vibrobot demo: {len(segments)} segments from {path_file} on each of '
          f'{", ".join(names)} ({args.world}); at least {longest:.1f} s of platform time; '
          f'output {out}', flush=True)
    for name, plan in plans.items():
        for note in plan.notes:
            print(f'  {name}: re-planned: {note}', flush=True)

    env = node_environment(domain_id)
    group = ProcessGroup(os.path.join(out, 'logs'), env)
    recording = os.path.join(out, 'recording')
    outcomes, failures, cancelled = {}, {}, False
    wall0 = time.monotonic()
    try:
        print(f'starting the recorder, the simulator and a driver and a planner for each '
              f'platform (ROS_DOMAIN_ID {env.get("ROS_DOMAIN_ID", "0")}, logs in '
              f'{group.log_dir}) ...', flush=True)
        group.start('recorder', 'vibrobot_ros.cli', ['record', '-o', recording])
        start_world(group, world, os.path.abspath(args.world), params_file, args.board_config,
                    args.real_time_factor,
                    simulator_args=['-p', f'publish_rate_hz:={WORLD_PUBLISH_RATE_HZ}',
                                    '-p', 'odom_twist_window_s:=0.0'],
                    planner_args=['-p', f'speed_margin:={PLANNER_SPEED_MARGIN}',
                                  '-p', f'goal_tolerance_m:={GOAL_TOLERANCE_M}',
                                  '-p', f'goal_tolerance_rad:={GOAL_TOLERANCE_RAD}'])
        start_view(group, args)
        outcomes, failures, cancelled = _run_goals(env, group, names, segments, max_step,
                                                   args, interrupted)
    except KeyboardInterrupt:
        cancelled = True
    except Exception as exc:  # noqa: BLE001 -- named in the summary; the nodes are stopped
        failures = {name: f'{type(exc).__name__}: {exc}' for name in names}
    finally:
        if interrupted:
            print('vibrobot demo: interrupted: stopping the nodes', file=sys.stderr, flush=True)
        for name in [n for n in reversed(group.names) if n != 'recorder']:
            group.stop(name)
        group.stop('recorder')
        group.stop()
    wall = time.monotonic() - wall0
    empty = _ensure_recording(recording)
    reports = {name: _summary(segments, plans[name], outcomes.get(name), failures.get(name),
                              cancelled or bool(interrupted), wall, args.board_config)
               for name in names}
    failed = [name for name in names if not reports[name]['success']]
    summary = {
        'world': os.path.abspath(args.world), 'platforms': reports,
        'success': not failed,
        'message': ('every platform reached its target' if not failed else '; '.join(
            f'{name}: {reports[name]["message"]}' for name in failed)),
        'total_wall_s': wall,
        'notes': ['the recording is empty: stopped before the recorder started'] if empty
        else [],
    }
    summary_path = os.path.join(out, 'summary.json')
    _dump_json(summary_path, summary)
    for name in names:
        print(f'--- {name} ---\n{_format_table(reports[name])}')
    if len(interrupted) <= 1:
        phase['plotting'] = True
        try:
            from ..plotting.recording import plot_world_paths
            waypoints = {name: [(p['x_m'], p['y_m'], p['psi_rad']) for p in
                                (s['target_pose'] for s in reports[name]['segments'])]
                         for name in names}
            print('wrote ' + plot_world_paths(recording, os.path.join(out, 'plots',
                                                                      'world_xy.png'),
                                              names, waypoints, world))
        except KeyboardInterrupt:
            print('vibrobot demo: plots interrupted', file=sys.stderr)
        except Exception as exc:  # noqa: BLE001 -- the recording and summary still count
            print(f'vibrobot demo: plots not written: {exc}', file=sys.stderr)
        finally:
            phase['plotting'] = False
    print(f'wrote {summary_path}\nrecording: {recording}')
    if interrupted:
        return 130
    if failed:
        print(f'vibrobot demo: FAILED: {summary["message"]}', file=sys.stderr)
        return 1
    return 0


def _run_goals(env, group, names, segments, max_step, args, interrupted):
    """Send the path to every platform at once; return (outcomes, failures, cancelled)."""
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        if key in env:
            os.environ[key] = env[key]
    from ._demo_client import DemoClient, StartupError
    t0 = time.monotonic()
    clients = {name: DemoClient(segments, max_step, namespace=name) for name in names}
    failures, cancelled, cancel_at = {}, False, None
    try:
        try:
            _wait_ready(clients, group, interrupted)
        except StartupError as exc:
            return ({n: c.outcome() for n, c in clients.items()},
                    dict.fromkeys(names, str(exc)), False)
        except KeyboardInterrupt:
            return {n: c.outcome() for n, c in clients.items()}, {}, True
        print(f'nodes ready after {time.monotonic() - t0:.1f} s; sending the path to '
              f'{", ".join(names)}', flush=True)
        start_wall = time.monotonic()
        for client in clients.values():
            client.send_goal()
        last_print = -math.inf
        while not all(c.finished for c in clients.values()):
            for client in clients.values():
                client.spin(0.02)
            dead = group.exited()
            if dead:
                failures = dict.fromkeys(names, group.describe_exit(*dead[0]))
                break
            late = time.monotonic() - start_wall > args.timeout
            if (interrupted or late) and not cancelled:
                why = 'interrupted' if interrupted else f'timeout after {args.timeout:g} s'
                print(f'\nvibrobot demo: {why}: cancelling the paths', flush=True)
                if late:
                    failures = dict.fromkeys(
                        names, f'timeout: cancelled after {args.timeout:g} s (--timeout)')
                for client in clients.values():
                    client.cancel()
                cancelled, cancel_at = True, time.monotonic()
            if cancel_at is not None and (len(interrupted) > 1 or
                                          time.monotonic() - cancel_at > CANCEL_WAIT_S):
                break
            if time.monotonic() - last_print >= PROGRESS_PERIOD_S:
                last_print = time.monotonic()
                for name, client in clients.items():
                    print(f'{name}: {client.progress_line(len(segments))}', flush=True)
        return {n: c.outcome() for n, c in clients.items()}, failures, cancelled
    finally:
        for client in clients.values():
            client.close()


def _wait_ready(clients, group, interrupted):
    """Wait until every platform's planner, odom and recording are there (StartupError)."""
    from ._demo_client import StartupError
    end = time.monotonic() + STARTUP_TIMEOUT_S
    for name, client in clients.items():
        left = end - time.monotonic()
        if left <= 0.0:
            raise StartupError(f'{name}: the nodes were not ready after '
                               f'{STARTUP_TIMEOUT_S:g} s')
        client.wait_ready(group, left, interrupted)
