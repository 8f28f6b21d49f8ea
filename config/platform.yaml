# Default platform and motor parameters of vibrobot_ros.
#
# Keys are the paper's symbols (Vartholomeos & Papadopoulos 2006).  This is a
# ROS 2 parameter file: the simulator node loads it with
#   --ros-args --params-file config/platform.yaml
# and every `vibrobot` subcommand reads it (override with --config / --set).
# SI units throughout (REP-103).
/**:
  ros__parameters:
    # --- platform (Table 2, Fig. 4) ---
    r: 0.00177        # eccentricity of the rotating mass [m]; Table 2
    m: 0.00021        # eccentric mass of each motor [kg]; Table 2
    M: 0.12           # mass of the platform base [kg]; Table 2
    l: 0.05           # side length of the equilateral base [m]; Table 2
    h_o: 0.004        # height of the motor axes above the ground [m]; Table 2
    mu: 0.5           # Coulomb friction coefficient, static = kinetic [-]; Table 2
    g: 9.81           # gravity [m/s^2]; not in the paper -- 9.81 reproduces its
                      # omega_sl = 8519.4 rpm and omega_c = 9685.6 rpm (Sec. 7.2)
    a: 0.1666666666666667  # d2/H [-]; not in the paper -- assumption a = 1/6,
                      # the middle of the admissible [0, 1/3] (Sec. 6 asks for
                      # an "average value" of a); motors at 2aH = H/3 from the centre
    I_zz: 2.5e-05     # polar inertia of the base [kg m^2]; not in the paper --
                      # assumption I_zz = M l^2 / 12 (uniform equilateral plate);
                      # below the 1e-4 bound of Sec. 6

    # --- DC vibration motor (Table 1, Eq. 10-11) ---
    R: 10.0           # armature resistance [ohm]; Table 1
    k_T: 0.00028647889756541143  # torque constant [N m/A]; derived from Table 1 by
                      # Eq. 10 at the nominal point, (1.4 V - 0.110 A * 10 ohm) /
                      # 10,000 rpm -- see params.derive_motor_constants
    c: 2.2918311805232915e-05    # Coulomb friction torque [N m]; from the 0.8 V
                      # starting voltage, k_T * 0.8 V / 10 ohm (Sec. 7.2)
    b: 8.207015875029353e-09     # viscous friction [N m s/rad]; steady state of
                      # Eq. 11 at 1.4 V and 10,000 rpm (Sec. 7.2)
    J: 6.57909e-10    # inertia of the eccentric load [kg m^2]; not in the paper --
                      # assumption J = m r^2 (point mass, rotor inertia neglected)
    V_nominal: 1.4    # nominal operating voltage [V]; Table 1 ("~1.4")

    # --- motor board (vibrobot_ros.board.BoardConfig; ROS parameters board.<name>) ---
    # The board runs the fast loop on its own clock: speed loop, phase lock, revolution
    # count, angle stops, watchdog, the queue of blocks.  The simulator simulates it, the
    # driver and the planner check and plan against the same values.
    board:
      rate_hz: 1000.0           # control loop rate [Hz, board clock]
      voltage_limit: 1.5        # |V| per motor, angle terms included [V]; the single
                                # cell of Sec. 10 (Table 1: ~1.4 V operating voltage)
      speed_margin: 0.03        # speeds stay this fraction below omega_tip (translation,
                                # Eq. 29-31) / omega_hop (rotation, Eq. 33) [-]
      ramp_rate: 20.0           # |dV/dt| of the speed loop [V/s]
      command_timeout: 0.5      # watchdog of open-ended motions [s of board time]; 0 off
      tracking_time_constant: 0.02  # speed loop closed-loop time constant [s]
      phase_time_constant: 0.05 # phase lock time constant [s]
      phase_authority: 0.05     # largest slow-down of the phase lock while running [-]
      sync_tolerance: 0.02      # phase errors within this: in step [rad]
      sync_timeout: 2.0         # not in step this long: PHASE_LOCK fault [s]
      phase_fault: 0.5          # phase error beyond this while running: fault [rad]
      gravity_compensation: 1.0 # gain on the (R/k_T) m g r sin(theta) term (Eq. 11) [-]
      stopped_speed: 1.0        # below this a motor counts as stopped [rad/s]
      status_rate_hz: 10.0      # periodic status reports [Hz, board clock]; every
                                # event is reported at once as well
