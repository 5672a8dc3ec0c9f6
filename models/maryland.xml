<!--
  Maryland (Tsai-Stamper) 3-DOF translational parallel manipulator.

  Numbers here are the defaults of maryland_mj.Params (SPEC §1-§3). They are not a
  second source of truth: maryland_mj.load_model() rewrites every length, mass,
  inertia, joint reference and motor constant from Params, and a test checks that
  this file, compiled as written, equals load_model() at the defaults.

  Frames: world origin at the base centre in the plane of the input hinges, z up.
  Limb i lives in a <frame> rotated by phi_i = 0, 120, 240 deg about z, so inside it
  x points radially outward through A_i and y along the hinge (tangent) direction.

  Each limb: input link (actuated hinge at A_i, angle theta_i), a bar at the knee B_i
  (hinge at B_i, the paper's theta_2i), and a parallelogram of two rods (rod_a at +w,
  rod_b at -w along y), each on its own hinge on the bar. The rods' far ends are closed
  onto the platform by <connect> equalities (ball joints at C_i +- w y_i). The platform
  side bar is rigid with the platform: it lies along its own hinge axis, so its rotation
  about that axis carries no information. The three parallelograms keep the platform
  level (it only translates); the free joint's rotation is held by the constraints.

  The body poses below are the home pose p = (0, 0, 0.35) m; every hinge's `ref`
  is its angle there, so qpos0 is the home pose and qpos holds the paper's angles:
    theta_i  = 0.62883582 rad (36.03 deg)  input link, from x_i, positive upward
    theta_2i = 1.78675683 rad (102.37 deg) bar hinge, relative to the input link
    beta_i   = 0                           rod hinge, beta = pi/2 - theta_3i
  (kinematics.limb_state computes them.)
-->
<mujoco model="maryland">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- 0.5 ms step; implicitfast integrates the joint damping Bm implicitly; Newton
       converges the stiff loop-closure constraints in a few iterations. No contacts:
       the mechanism's parts never touch in its workspace. -->
  <option timestep="0.0005" integrator="implicitfast" solver="Newton" iterations="50"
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
      <!-- Loop closures: solref time constant 1 ms = 2 x timestep (MuJoCo's modelling
           guidance: no smaller than twice the step), critically damped. Impedance
           0.9999 makes the closures nearly hard: the violation under the gravity load is
           of order (1 - d)/d * a / k ~ 1e-9 m, well below the 1e-7 m accuracy target. -->
      <equality solref="0.001 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
      <default class="input">
        <!-- armature = rotor inertia Jm (+ I_m), damping = motor viscous friction Bm -->
        <joint type="hinge" axis="0 -1 0" armature="0.00434" damping="0.07812"/>
      </default>
      <default class="bar_hinge">
        <joint type="hinge" axis="0 -1 0"/>
      </default>
      <default class="rod_hinge">
        <!-- perpendicular to the parallelogram's plane -->
        <joint type="hinge" axis="0 0 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
      <site size="0.004" group="3" rgba="1 0 0 1"/>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="maryland">
      <geom name="base_plate" class="visual" type="cylinder" size="0.19 0.005" pos="0 0 -0.03"
            material="base"/>
      <frame name="limb0_frame" euler="0 0 0">
        <geom name="limb0_motor" class="visual" type="cylinder" size="0.025 0.02"
              pos="0.15 0 0" euler="1.5707963 0 0" material="motor"/>
      </frame>
      <frame name="limb1_frame" euler="0 0 2.0943951">
        <geom name="limb1_motor" class="visual" type="cylinder" size="0.025 0.02"
              pos="0.15 0 0" euler="1.5707963 0 0" material="motor"/>
      </frame>
      <frame name="limb2_frame" euler="0 0 4.1887902">
        <geom name="limb2_motor" class="visual" type="cylinder" size="0.025 0.02"
              pos="0.15 0 0" euler="1.5707963 0 0" material="motor"/>
      </frame>
    </body>

    <!-- Limb 0, phi = 0. Masses are the lumped distribution of the dynamics oracle
         (SPEC §2): the input link is a uniform rod (m_a a^2/12 about its centre); each
         rod of mass m_b is two point masses m_b/2 at its ends, i.e. mass m_b at its
         middle with m_b b^2/4 across it and ~0 along it; the bar is as good as massless
         (MuJoCo needs a positive mass on a moving body: 1e-9 kg). -->
    <frame name="limb0" euler="0 0 0">
      <body name="limb0_input" childclass="maryland" pos="0.15 0 0" axisangle="0 -1 0 0.62883582">
        <joint name="limb0_input" class="input" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb0_input" class="visual" type="capsule" fromto="0 0 0 0.2 0 0" size="0.008"
              material="link"/>
        <site name="limb0_knee" pos="0.2 0 0"/>
        <body name="limb0_bar" pos="0.2 0 0" axisangle="0 -1 0 1.78675683">
          <joint name="limb0_bar" class="bar_hinge" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb0_bar" class="visual" type="capsule" fromto="0 -0.03 0 0 0.03 0"
                size="0.006" material="bar"/>
          <body name="limb0_rod_a" pos="0 0.03 0">
            <joint name="limb0_rod_a" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb0_rod_a" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb0_rod_a_tip" pos="0.35 0 0"/>
          </body>
          <body name="limb0_rod_b" pos="0 -0.03 0">
            <joint name="limb0_rod_b" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb0_rod_b" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb0_rod_b_tip" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Limb 1, phi = 120 deg: the same chain. -->
    <frame name="limb1" euler="0 0 2.0943951">
      <body name="limb1_input" childclass="maryland" pos="0.15 0 0" axisangle="0 -1 0 0.62883582">
        <joint name="limb1_input" class="input" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb1_input" class="visual" type="capsule" fromto="0 0 0 0.2 0 0" size="0.008"
              material="link"/>
        <site name="limb1_knee" pos="0.2 0 0"/>
        <body name="limb1_bar" pos="0.2 0 0" axisangle="0 -1 0 1.78675683">
          <joint name="limb1_bar" class="bar_hinge" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb1_bar" class="visual" type="capsule" fromto="0 -0.03 0 0 0.03 0"
                size="0.006" material="bar"/>
          <body name="limb1_rod_a" pos="0 0.03 0">
            <joint name="limb1_rod_a" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb1_rod_a" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb1_rod_a_tip" pos="0.35 0 0"/>
          </body>
          <body name="limb1_rod_b" pos="0 -0.03 0">
            <joint name="limb1_rod_b" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb1_rod_b" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb1_rod_b_tip" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Limb 2, phi = 240 deg: the same chain. -->
    <frame name="limb2" euler="0 0 4.1887902">
      <body name="limb2_input" childclass="maryland" pos="0.15 0 0" axisangle="0 -1 0 0.62883582">
        <joint name="limb2_input" class="input" ref="0.62883582"/>
        <inertial pos="0.1 0 0" mass="0.1" diaginertia="1e-8 0.00033333333 0.00033333333"/>
        <geom name="limb2_input" class="visual" type="capsule" fromto="0 0 0 0.2 0 0" size="0.008"
              material="link"/>
        <site name="limb2_knee" pos="0.2 0 0"/>
        <body name="limb2_bar" pos="0.2 0 0" axisangle="0 -1 0 1.78675683">
          <joint name="limb2_bar" class="bar_hinge" ref="1.78675683"/>
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
          <geom name="limb2_bar" class="visual" type="capsule" fromto="0 -0.03 0 0 0.03 0"
                size="0.006" material="bar"/>
          <body name="limb2_rod_a" pos="0 0.03 0">
            <joint name="limb2_rod_a" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb2_rod_a" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb2_rod_a_tip" pos="0.35 0 0"/>
          </body>
          <body name="limb2_rod_b" pos="0 -0.03 0">
            <joint name="limb2_rod_b" class="rod_hinge"/>
            <inertial pos="0.175 0 0" mass="0.05" diaginertia="1e-8 0.00153125 0.00153125"/>
            <geom name="limb2_rod_b" class="visual" type="capsule" fromto="0 0 0 0.35 0 0"
                  size="0.004" material="rod"/>
            <site name="limb2_rod_b_tip" pos="0.35 0 0"/>
          </body>
        </body>
      </body>
    </frame>

    <!-- Moving platform, mass m_p (payload included), a disk of radius r + w = 0.08 m.
         Its inertia matters little: the parallelograms forbid rotation. The sites are
         the rods' far ends C_i +- w y_i, in each limb's rotated frame. -->
    <body name="platform" childclass="maryland" pos="0 0 0.35">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.00032 0.00032 0.00064"/>
      <geom name="platform" class="visual" type="cylinder" size="0.08 0.005" material="platform"/>
      <site name="platform_center" pos="0 0 0"/>
      <frame name="platform_limb0" euler="0 0 0">
        <site name="limb0_c_a" pos="0.05 0.03 0"/>
        <site name="limb0_c_b" pos="0.05 -0.03 0"/>
      </frame>
      <frame name="platform_limb1" euler="0 0 2.0943951">
        <site name="limb1_c_a" pos="0.05 0.03 0"/>
        <site name="limb1_c_b" pos="0.05 -0.03 0"/>
      </frame>
      <frame name="platform_limb2" euler="0 0 4.1887902">
        <site name="limb2_c_a" pos="0.05 0.03 0"/>
        <site name="limb2_c_b" pos="0.05 -0.03 0"/>
      </frame>
    </body>
  </worldbody>

  <equality>
    <connect name="limb0_rod_a_closure" class="maryland" site1="limb0_rod_a_tip" site2="limb0_c_a"/>
    <connect name="limb0_rod_b_closure" class="maryland" site1="limb0_rod_b_tip" site2="limb0_c_b"/>
    <connect name="limb1_rod_a_closure" class="maryland" site1="limb1_rod_a_tip" site2="limb1_c_a"/>
    <connect name="limb1_rod_b_closure" class="maryland" site1="limb1_rod_b_tip" site2="limb1_c_b"/>
    <connect name="limb2_rod_a_closure" class="maryland" site1="limb2_rod_a_tip" site2="limb2_c_a"/>
    <connect name="limb2_rod_b_closure" class="maryland" site1="limb2_rod_b_tip" site2="limb2_c_b"/>
  </equality>

  <!-- Plain torque actuators on the input joints, in limb order (N·m). load_model()
       replaces them by the DC motor of SPEC §3 when asked to (motor="python"/"native"). -->
  <actuator>
    <motor name="limb0_motor" joint="limb0_input"/>
    <motor name="limb1_motor" joint="limb1_input"/>
    <motor name="limb2_motor" joint="limb2_input"/>
  </actuator>

  <keyframe>
    <!-- qpos: per limb (input, bar, rod_a, rod_b), then the platform (x y z, qw qx qy qz) -->
    <key name="home" qpos="0.62883582 1.78675683 0 0  0.62883582 1.78675683 0 0  0.62883582 1.78675683 0 0  0 0 0.35 1 0 0 0"/>
  </keyframe>
</mujoco>
