<!--
  Maryland (Tsai-Stamper) 3-DOF translational parallel manipulator.

  Numbers here are the defaults of maryland_mj.Params (docs/model.md §2, §5). They are
  not a second source of truth: maryland_mj.load_model() rewrites every length, mass,
  inertia, joint reference, key and motor constant from Params, and a test checks that
  this file, compiled as written, equals load_model() at the defaults.

  Frames: world origin at the base centre in the plane of the input hinges, z up.
  Limb i (i = 1, 2, 3, the number of its motor in every output) lives in a <frame>
  rotated by phi_i = 0, 120, 240 deg about z, so inside it x points radially outward
  through A_i and y along the hinge (tangent) direction.

  Each limb: input link (actuated hinge at A_i, angle theta_i), a knee bar at B_i (hinge
  at B_i, the paper's theta_2i), and a parallelogram of two rods (rod_a at +w, rod_b at
  -w along y), each on its own hinge on the bar. The rods' far ends are closed onto the
  platform by <connect> equalities (ball joints at C_i +- w y_i). The platform-side bar
  is rigid with the platform: it lies along its own hinge axis, so its rotation about
  that axis carries no information. The three parallelograms keep the platform level
  (it only translates); the free joint's rotation is held by the constraints.

  Names carry their kind: limbI_input_link (body), limbI_input_joint, limbI_knee_site,
  limbI_rod_a_closure (equality), limbI_motor (actuator).

  The body poses below are the home pose p = (0, 0, 0.35) m; every hinge's `ref`
  is its angle there, so qpos0 is the home pose and qpos holds the paper's angles:
    theta_i  = 0.62883582 rad (36.03 deg)  input link, from x_i, positive upward
    theta_2i = 1.78675683 rad (102.37 deg) bar hinge, relative to the input link
    beta_i   = 0                           rod hinge, beta = pi/2 - theta_3i
  (maryland_mj.kinematics.limb_state computes them.)
-->
<mujoco model="maryland">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- 1 ms RK4 step, what maryland_mj.physics.model.default_physics gives (and
       load_model writes here: one RK4 step per control period meets docs/accuracy.md's
       criterion); Newton converges the stiff loop-closure constraints in a few
       iterations. No contacts: the mechanism's parts never touch in its workspace. -->
  <option timestep="0.001" integrator="RK4" solver="Newton" iterations="50"
          tolerance="1e-10" jacobian="dense">
    <flag contact="disable"/>
  </option>

  <asset>
    <material name="base" rgba="0.35 0.35 0.38 1"/>
    <material name="link" rgba="0.85 0.45 0.15 1"/>
    <material name="rod" rgba="0.75 0.75 0.78 1"/>
    <material name="bar" rgba="0.25 0.45 0.75 1"/>
    <material name="platform" rgba="0.2 0.6 0.35 1"/>
    <material name="motor" rgba="0.1 0.1 0.1 1"/>
  </asset>

  <default>
    <default class="maryland">
      <!-- Loop closures: solref time constant 4 ms (load_model writes
           Params.closure_time_constant here), critically damped; impedance 0.9999
           makes them nearly hard. 4 ms is 4 steps of the default 1 ms RK4 step (MuJoCo
           lifts any time constant below 2 steps to 2 steps, so a shorter one would make
           the constraint depend on the step), and with it RK4 at 1 ms is 7x closer to
           the converged run than with 1-2 ms (speed-tuned PID, circle: 2.5e-5 against
           1.8e-4), while the closure violation, the constraint's own compliance, stays
           <= 1.5e-7 m (docs/accuracy.md). -->
      <equality solref="0.004 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
      <site size="0.004" group="3" rgba="1 0 0 1"/>
      <!-- Every geom is visual: no contacts, no mass (the <inertial>s carry the masses). -->
      <geom contype="0" conaffinity="0" group="2" mass="0"/>
      <default class="input_link">
        <!-- armature = rotor inertia Jm (+ I_m), damping = motor viscous friction Bm -->
        <joint type="hinge" axis="0 -1 0" armature="0.00434" damping="0.07812"/>
        <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.008" material="link"/>
      </default>
      <default class="knee_bar">
        <joint type="hinge" axis="0 -1 0"/>
        <geom type="capsule" fromto="0 -0.03 0 0 0.03 0" size="0.006" material="bar"/>
      </default>
      <default class="rod">
        <!-- perpendicular to the parallelogram's plane -->
        <joint type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.004" material="rod"/>
      </default>
      <default class="motor">
        <geom type="cylinder" size="0.025 0.02" pos="0.15 0 0" euler="1.5707963 0 0"
              material="motor"/>
        <!-- Torque actuator (N·m) limited to the DC motor's stall torque Kt Vmax / Ra =
             2.4428571 N·m. load_model(motor="python"|"native") makes it the DC motor
             of docs/model.md §5 with ctrl = voltage in [-Vmax, Vmax]. -->
        <motor ctrlrange="-2.4428571 2.4428571"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="maryland">
      <geom name="base_visual" type="cylinder" size="0.19 0.005" pos="0 0 -0.03"
            material="base"/>
      <frame name="limb1_base_frame" euler="0 0 0">
        <geom name="limb1_motor_visual" class="motor"/>
      </frame>
      <frame name="limb2_base_frame" euler="0 0 2.0943951">
        <geom name="limb2_motor_visual" class="motor"/>
      </frame>
      <frame name="limb3_base_frame" euler="0 0 4.1887902">
        <geom name="limb3_motor_visual" class="motor"/>
      </frame>
    </body>

    <!-- Masses are the lumped distribution of the dynamics oracle (docs/model.md §4):
         the input link is a uniform rod (m_a a^2/12 about its centre); each rod of
         mass m_b is two point masses m_b/2 at its ends, i.e. mass m_b at its middle
         with m_b b^2/4 across it and ~0 along it; the knee bar is as good as massless
         (MuJoCo needs a positive mass on a moving body: 1e-9 kg). -->

    <!-- Limb 1, phi = 0. -->
    <frame name="limb1_frame" euler="0 0 0">
      <body name="limb1_input_link" childclass="input_link" pos="0.15 0 0"
            axisangle="0 -1 0 0.62883582">
        <joint name="limb1_input_joint" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb1_input_visual"/>
        <site name="limb1_knee_site" pos="0.2 0 0"/>
        <body name="limb1_bar_link" childclass="knee_bar" pos="0.2 0 0"
              axisangle="0 -1 0 1.78675683">
          <joint name="limb1_bar_joint" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb1_bar_visual"/>
          <body name="limb1_rod_a_link" childclass="rod" pos="0 0.03 0">
            <joint name="limb1_rod_a_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb1_rod_a_visual"/>
            <site name="limb1_rod_a_tip_site" pos="0.35 0 0"/>
          </body>
          <body name="limb1_rod_b_link" childclass="rod" pos="0 -0.03 0">
            <joint name="limb1_rod_b_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb1_rod_b_visual"/>
            <site name="limb1_rod_b_tip_site" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Limb 2, phi = 120 deg. The same chain. -->
    <frame name="limb2_frame" euler="0 0 2.0943951">
      <body name="limb2_input_link" childclass="input_link" pos="0.15 0 0"
            axisangle="0 -1 0 0.62883582">
        <joint name="limb2_input_joint" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb2_input_visual"/>
        <site name="limb2_knee_site" pos="0.2 0 0"/>
        <body name="limb2_bar_link" childclass="knee_bar" pos="0.2 0 0"
              axisangle="0 -1 0 1.78675683">
          <joint name="limb2_bar_joint" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb2_bar_visual"/>
          <body name="limb2_rod_a_link" childclass="rod" pos="0 0.03 0">
            <joint name="limb2_rod_a_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb2_rod_a_visual"/>
            <site name="limb2_rod_a_tip_site" pos="0.35 0 0"/>
          </body>
          <body name="limb2_rod_b_link" childclass="rod" pos="0 -0.03 0">
            <joint name="limb2_rod_b_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb2_rod_b_visual"/>
            <site name="limb2_rod_b_tip_site" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Limb 3, phi = 240 deg. The same chain. -->
    <frame name="limb3_frame" euler="0 0 4.1887902">
      <body name="limb3_input_link" childclass="input_link" pos="0.15 0 0"
            axisangle="0 -1 0 0.62883582">
        <joint name="limb3_input_joint" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb3_input_visual"/>
        <site name="limb3_knee_site" pos="0.2 0 0"/>
        <body name="limb3_bar_link" childclass="knee_bar" pos="0.2 0 0"
              axisangle="0 -1 0 1.78675683">
          <joint name="limb3_bar_joint" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb3_bar_visual"/>
          <body name="limb3_rod_a_link" childclass="rod" pos="0 0.03 0">
            <joint name="limb3_rod_a_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb3_rod_a_visual"/>
            <site name="limb3_rod_a_tip_site" pos="0.35 0 0"/>
          </body>
          <body name="limb3_rod_b_link" childclass="rod" pos="0 -0.03 0">
            <joint name="limb3_rod_b_joint"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb3_rod_b_visual"/>
            <site name="limb3_rod_b_tip_site" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Moving platform, mass m_p (payload included), a disk of radius r + w = 0.08 m.
         Its inertia matters little: the parallelograms forbid rotation. The sites are
         the rods' far ends C_i +- w y_i, in each limb's rotated frame. -->
    <body name="platform" childclass="maryland" pos="0 0 0.35">
      <freejoint name="platform_joint"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.00032 0.00032 0.00064"/>
      <geom name="platform_visual" type="cylinder" size="0.08 0.005" material="platform"/>
      <site name="platform_center_site" pos="0 0 0"/>
      <frame name="limb1_platform_frame" euler="0 0 0">
        <site name="limb1_platform_a_site" pos="0.05 0.03 0"/>
        <site name="limb1_platform_b_site" pos="0.05 -0.03 0"/>
      </frame>
      <frame name="limb2_platform_frame" euler="0 0 2.0943951">
        <site name="limb2_platform_a_site" pos="0.05 0.03 0"/>
        <site name="limb2_platform_b_site" pos="0.05 -0.03 0"/>
      </frame>
      <frame name="limb3_platform_frame" euler="0 0 4.1887902">
        <site name="limb3_platform_a_site" pos="0.05 0.03 0"/>
        <site name="limb3_platform_b_site" pos="0.05 -0.03 0"/>
      </frame>
    </body>
  </worldbody>

  <equality>
    <connect name="limb1_rod_a_closure" class="maryland" site1="limb1_rod_a_tip_site"
             site2="limb1_platform_a_site"/>
    <connect name="limb1_rod_b_closure" class="maryland" site1="limb1_rod_b_tip_site"
             site2="limb1_platform_b_site"/>
    <connect name="limb2_rod_a_closure" class="maryland" site1="limb2_rod_a_tip_site"
             site2="limb2_platform_a_site"/>
    <connect name="limb2_rod_b_closure" class="maryland" site1="limb2_rod_b_tip_site"
             site2="limb2_platform_b_site"/>
    <connect name="limb3_rod_a_closure" class="maryland" site1="limb3_rod_a_tip_site"
             site2="limb3_platform_a_site"/>
    <connect name="limb3_rod_b_closure" class="maryland" site1="limb3_rod_b_tip_site"
             site2="limb3_platform_b_site"/>
  </equality>

  <!-- One motor per input joint, in limb order. -->
  <actuator>
    <motor name="limb1_motor" class="motor" joint="limb1_input_joint"/>
    <motor name="limb2_motor" class="motor" joint="limb2_input_joint"/>
    <motor name="limb3_motor" class="motor" joint="limb3_input_joint"/>
  </actuator>

  <keyframe>
    <!-- qpos: per limb (input, bar, rod_a, rod_b), then the platform (x y z, qw qx qy qz);
         ctrl: the oracle's static holding torque at home (N·m), so that the home pose is
         an equilibrium. For the DC motors load_model writes the holding voltage
         Ra tau / Kt into ctrl and the current tau / Kt into act. -->
    <key name="home"
         qpos="0.62883582 1.78675683 0 0  0.62883582 1.78675683 0 0  0.62883582 1.78675683 0 0  0 0 0.35 1 0 0 0"
         ctrl="0.4954497 0.4954497 0.4954497"/>
  </keyframe>
</mujoco>
