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
