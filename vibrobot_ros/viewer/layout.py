"""
The Foxglove layout of the view: ``config/foxglove/vibrobot_layout.json`` is this module's output.

Built with ``foxglove.layouts`` (the SDK's typed layout model), so the file follows the
app's layout schema; regenerate it after a change with::

    .venv/bin/python -m vibrobot_ros.viewer.layout > config/foxglove/vibrobot_layout.json

(a test checks that the file is up to date).  Every topic it names but the ``/view/*``
ones is a ROS topic of the simulator, relayed live by the view node and recorded by
``vibrobot record`` and the demo, so the same layout replays a recording
(:data:`RECORDED_TOPICS`); ``/view/scene`` (the trail) and ``/view/progress`` exist live only.

- a 3-D panel following ``base_link`` over the ``odom`` grid: the URDF from
  ``/robot_description`` with the motor joints from ``/joint_states`` (the eccentric masses
  turn), ``/tf``, the leg-force arrows of ``/leg_forces/markers`` (friction green while a
  leg sticks, red while it slides; normal forces blue) and ``/view/scene`` (the base
  triangle, heading, masses and the trail of the path);
- plots of x and y [um] and psi [mrad] (a user script converts ``/odom``'s quaternion),
  of the motor speeds (``/joint_states`` velocity D, E, F [rad/s]), and of the planner's
  progress (``/view/progress`` fraction, ``/board/status`` blocks done).
"""

import json
import sys

import foxglove.layouts as fl

__all__ = ['RECORDED_TOPICS', 'LIVE_TOPICS', 'build_layout', 'layout_json', 'main']

#: Topics of the layout that the simulator publishes (and a recording holds).
RECORDED_TOPICS = ('/robot_description', '/joint_states', '/tf', '/leg_forces/markers',
                   '/odom', '/board/status')
#: Topics of the layout that only the view node makes.
LIVE_TOPICS = ('/view/scene', '/view/progress')

POSE_SCRIPT_OUTPUT = '/foxglove_script/vibrobot_pose'
POSE_SCRIPT = f"""\
// x, y [um] and psi [mrad] of base_link in odom, from /odom (the simulator's odometry).
// psi = 2 atan2(q.z, q.w): the orientation is a rotation about z only (REP-103 planar pose).
import {{ Input }} from "./types.ts";

type Output = {{ x_um: number; y_um: number; psi_mrad: number }};

export const inputs = ["/odom"];
export const output = "{POSE_SCRIPT_OUTPUT}";

export default function script(event: Input<"/odom">): Output {{
  const p = event.message.pose.pose.position;
  const q = event.message.pose.pose.orientation;
  return {{ x_um: p.x * 1e6, y_um: p.y * 1e6, psi_mrad: 2e3 * Math.atan2(q.z, q.w) }};
}}
"""


def _plot(title, series):
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=value, label=label) for value, label in series],
        show_legend=True, legend_display='top'))


def _three_dee():
    return fl.ThreeDeePanel(title='platform', config=fl.ThreeDeeConfig(
        follow_tf='base_link', fixed_frame='odom', follow_mode='follow-position',
        camera_state=fl.ThreeDeeCameraState(distance=0.15, perspective=True, phi=50.0,
                                            theta_offset=45.0, near=1e-4, far=10.0),
        layers={
            'grid': fl.BaseRendererGridLayerSettings(
                instance_id='grid', label='grid (1 mm)', frame_id='odom', size=0.1,
                divisions=100, line_width=0.5, color='#808080a0'),
            'urdf': fl.BaseRendererUrdfLayerSettings(
                instance_id='urdf', label='platform (URDF)', source_type='topic',
                topic='/robot_description', control_mode='jointStates',
                joint_states_topic='/joint_states', display_mode='visual', opacity=0.6),
        },
        topics={
            '/leg_forces/markers': fl.BaseRendererRosMarkerTopicSettings(visible=True),
            '/view/scene': fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        }))


def build_layout():
    """Return the layout (a ``foxglove.layouts.Layout``)."""
    plots = fl.SplitContainer(direction='column', items=[
        fl.SplitItem(proportion=1, content=_plot('position [um]', [
            (f'{POSE_SCRIPT_OUTPUT}.x_um', 'x'), (f'{POSE_SCRIPT_OUTPUT}.y_um', 'y')])),
        fl.SplitItem(proportion=1, content=_plot('heading psi [mrad]', [
            (f'{POSE_SCRIPT_OUTPUT}.psi_mrad', 'psi')])),
        fl.SplitItem(proportion=1, content=_plot('motor speeds [rad/s]', [
            ('/joint_states.velocity[0]', 'D'), ('/joint_states.velocity[1]', 'E'),
            ('/joint_states.velocity[2]', 'F')])),
        fl.SplitItem(proportion=1, content=_plot('planner progress', [
            ('/view/progress.fraction', 'revolutions done / planned (live)'),
            ('/board/status.blocks_done', 'blocks done (board)')])),
    ])
    return fl.Layout(
        content=fl.SplitContainer(direction='row', items=[
            fl.SplitItem(proportion=3, content=_three_dee()),
            fl.SplitItem(proportion=2, content=plots)]),
        user_scripts={'vibrobot_pose': fl.UserScript(name='vibrobot pose (x, y, psi)',
                                                     source_code=POSE_SCRIPT)})


def layout_json():
    """Return the layout file's text (indented JSON, newline at the end)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + '\n'


def main():
    """Print the layout file."""
    sys.stdout.write(layout_json())
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
