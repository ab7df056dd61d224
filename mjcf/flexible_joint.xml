<!--
  Single-link flexible joint robot of Elouni et al., section 4.1, equation (123).

  qpos = [theta_m, theta_l], qvel = [omega_m, omega_l]; x = [qpos[0], qvel[0], qpos[1], qvel[1]].
  Two sibling bodies turn about the same horizontal axis (world +y):
    rotor  inertia Jm about the axis, viscous damping Bv, driven by the motor (gain Ktau, input in volts)
    link   mass m, centre of mass a distance h below the axis at theta_l = 0 (hanging: stable),
           inertia Jl about the axis (MuJoCo adds m h^2 to the inertia about the centre of mass,
           so the inertial below carries Jl - m h^2)
  They are coupled by a fixed tendon L = theta_l - theta_m with stiffness k and spring length 0.
  Contacts, limits, armature, friction loss and control clamping are all off.
  The numbers here are Table 1; ftc.plant replaces them through MjSpec at load time.
-->
<mujoco model="flexible_joint">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" group="1"/>
    <joint armature="0" frictionloss="0" limited="false"/>
  </default>

  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <worldbody>
    <light name="key" pos="0 -1 1" dir="0 1 -1"/>
    <geom name="base" type="box" size="0.03 0.01 0.03" pos="0 0.03 0" rgba="0.4 0.4 0.45 1"/>

    <body name="rotor" pos="0 0 0">
      <joint name="theta_m" type="hinge" axis="0 1 0" damping="0.0046"/>
      <inertial pos="0 0 0" mass="0.1" diaginertia="0.0037 0.0037 0.0037"/>
      <geom name="rotor" type="cylinder" size="0.012 0.004" pos="0 0.012 0" euler="1.5707963267948966 0 0"
            rgba="0.85 0.45 0.1 1"/>
      <geom name="rotor_mark" type="box" size="0.011 0.0045 0.0015" pos="0 0.012 -0.005" rgba="0.1 0.1 0.1 1"/>
    </body>

    <body name="link" pos="0 0 0">
      <joint name="theta_l" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 -0.0155" mass="0.204" diaginertia="0.09295 0.09295 0.09295"/>
      <geom name="link" type="capsule" fromto="0 0 0 0 0 -0.031" size="0.003" rgba="0.2 0.5 0.85 1"/>
      <geom name="link_com" type="sphere" size="0.006" pos="0 0 -0.0155" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>

  <tendon>
    <fixed name="spring" stiffness="0.18" springlength="0">
      <joint joint="theta_m" coef="-1"/>
      <joint joint="theta_l" coef="1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="motor" joint="theta_m" gear="0.08" ctrllimited="false"/>
  </actuator>
</mujoco>
