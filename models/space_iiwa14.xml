<!--
  Free-floating space manipulator: a cubic spacecraft base with a KUKA LBR iiwa 14 R820 on its top face.
  Written for mjx-debris from the published iiwa14 data (KUKA data sheet limits; link frames, masses,
  centres of mass and inertias as in drake's iiwa14 URDF), see shared/GUIDE.md section 3.
  Every link frame is its joint frame (z axis = joint axis), as in the URDF.
  Base size and mass are defaults; mjx_debris.model.load() rewrites them from the config.
  Physics contacts are off: collision is judged from point distances (paper eqs. 37-38).
-->
<mujoco model="space_iiwa14">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.005" gravity="0 0 0" integrator="RK4"/>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.85 0.85 0.85 1"/>
    <joint damping="0" armature="0" limited="true"/>
  </default>

  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <body name="base" pos="0 0 0">
      <freejoint name="base_free"/>
      <inertial pos="0 0 0" mass="100" diaginertia="16.6666667 16.6666667 16.6666667"/>
      <geom name="base_box" type="box" size="0.5 0.5 0.5" rgba="0.75 0.65 0.35 1"/>
      <body name="link1" pos="0 0 0.6575">
        <joint name="joint1" axis="0 0 1" range="-2.96705973 2.96705973"/>
        <inertial pos="0 -0.03 0.12" mass="5.76" diaginertia="0.0333 0.033 0.0123"/>
        <geom name="link1_capsule" type="capsule" fromto="0 0 0 0 0 0.2025" size="0.07"/>
        <body name="link2" pos="0 0 0.2025" quat="0 0 0.70710678 0.70710678">
          <joint name="joint2" axis="0 0 1" range="-2.09439510 2.09439510"/>
          <inertial pos="0.0003 0.059 0.042" mass="6.35" diaginertia="0.0305 0.0304 0.011"/>
          <geom name="link2_capsule" type="capsule" fromto="0 0 0 0 0.2045 0" size="0.07"/>
          <body name="link3" pos="0 0.2045 0" quat="0 0 0.70710678 0.70710678">
            <joint name="joint3" axis="0 0 1" range="-2.96705973 2.96705973"/>
            <inertial pos="0 0.03 0.13" mass="3.5" diaginertia="0.025 0.0238 0.0076"/>
            <geom name="link3_capsule" type="capsule" fromto="0 0 0 0 0 0.2155" size="0.065"/>
            <body name="link4" pos="0 0 0.2155" quat="0.70710678 0.70710678 0 0">
              <joint name="joint4" axis="0 0 1" range="-2.09439510 2.09439510"/>
              <inertial pos="0 0.067 0.034" mass="3.5" diaginertia="0.017 0.0164 0.006"/>
              <geom name="link4_capsule" type="capsule" fromto="0 0 0 0 0.1845 0" size="0.065"/>
              <body name="link5" pos="0 0.1845 0" quat="0 0 0.70710678 0.70710678">
                <joint name="joint5" axis="0 0 1" range="-2.96705973 2.96705973"/>
                <inertial pos="0.0001 0.021 0.076" mass="3.5" diaginertia="0.01 0.0087 0.00449"/>
                <geom name="link5_capsule" type="capsule" fromto="0 0 0 0 0 0.2155" size="0.06"/>
                <body name="link6" pos="0 0 0.2155" quat="0.70710678 0.70710678 0 0">
                  <joint name="joint6" axis="0 0 1" range="-2.09439510 2.09439510"/>
                  <inertial pos="0 0.0006 0.0004" mass="1.8" diaginertia="0.0049 0.0047 0.0036"/>
                  <geom name="link6_capsule" type="capsule" fromto="0 0 0 0 0.081 0" size="0.06"/>
                  <body name="link7" pos="0 0.081 0" quat="0 0 0.70710678 0.70710678">
                    <joint name="joint7" axis="0 0 1" range="-3.05432619 3.05432619"/>
                    <inertial pos="0 0 0.02" mass="1.2" diaginertia="0.001 0.001 0.001"/>
                    <geom name="link7_capsule" type="capsule" fromto="0 0 0 0 0 0.045" size="0.04"/>
                    <site name="ee" pos="0 0 0.045" size="0.02" rgba="1 0.2 0.2 1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- Debris, moved by the environment each control period (mocap bodies add no degrees of freedom). -->
    <body name="capture_point" mocap="true" pos="0.6 0 1.5">
      <geom name="capture_sphere" type="sphere" size="0.05" rgba="0.1 0.8 0.1 0.8"/>
    </body>
    <body name="debris" mocap="true" pos="0.9 0 1.5">
      <geom name="debris_box" type="box" size="0.15 0.25 0.1" rgba="0.3 0.3 0.9 0.6"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-320 320"/>
    <motor name="motor2" joint="joint2" ctrlrange="-320 320"/>
    <motor name="motor3" joint="joint3" ctrlrange="-176 176"/>
    <motor name="motor4" joint="joint4" ctrlrange="-176 176"/>
    <motor name="motor5" joint="joint5" ctrlrange="-110 110"/>
    <motor name="motor6" joint="joint6" ctrlrange="-40 40"/>
    <motor name="motor7" joint="joint7" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
