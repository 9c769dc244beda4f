<mujoco model="tmaze_planar">
  <compiler angle="radian"/>

  <option timestep="0.008" integrator="implicitfast"/>

  <size nkey="1"/>

  <statistic extent="1"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <default class="robot/main">
      <default class="robot/khepera">
        <general ctrlrange="-127 127" ctrllimited="true" forcelimited="true" forcerange="-0.0004 0.0004" input="vel" biastype="affine" gainprm="0.0005" biasprm="0 0 -0.0005"/>
        <default class="robot/visual">
          <geom contype="0" conaffinity="0" group="2" density="0"/>
        </default>
        <default class="robot/collision">
          <geom contype="2" conaffinity="2" group="3" solref="0.016" solimp="0.95 0.99" density="0"/>
        </default>
        <default class="robot/ir">
          <site size="0.002 0.003 0.001" type="box" group="4" rgba="0.9 0.1 0.1 1"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <texture type="2d" colorspace="auto" name="grid" builtin="checker" rgb1="0.86 0.86 0.84" rgb2="0.78 0.78 0.76" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="7.28571 7.28571"/>
  </asset>

  <worldbody>
    <geom name="floor" size="0.71 0.71 0.01" pos="0 0.235 0" type="plane" material="floor"/>
    <camera name="top" pos="0 0.235 1.47267"/>
    <light name="sun" castshadow="false" pos="0 0.235 3" diffuse="0.5 0.5 0.5" type="directional"/>
    <body name="maze">
      <geom name="wall0" size="0.005 0.08 0.025" pos="-0.505 0.5 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall1" size="0.215 0.005 0.025" pos="-0.285 0.425 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall2" size="0.505 0.005 0.025" pos="0.005 0.575 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall3" size="0.005 0.265 0.025" pos="-0.075 0.155 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall4" size="0.075 0.005 0.025" pos="0.005 -0.105 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall5" size="0.005 0.265 0.025" pos="0.075 0.165 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall6" size="0.215 0.005 0.025" pos="0.295 0.425 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="wall7" size="0.005 0.07 0.025" pos="0.505 0.5 0.025" type="box" contype="2" conaffinity="2" solref="0.016" solimp="0.95 0.99" rgba="0.55 0.42 0.3 1"/>
      <geom name="goal_L" size="0.075 0.07 0.0005" pos="-0.425 0.5 0.0005" type="box" contype="0" conaffinity="0" group="1" rgba="0.95 0.8 0.1 0.6"/>
      <geom name="goal_R" size="0.075 0.07 0.0005" pos="0.425 0.5 0.0005" type="box" contype="0" conaffinity="0" group="1" rgba="0.95 0.8 0.1 0.6"/>
    </body>
    <body name="robot/khepera" childclass="robot/khepera" pos="0 0 0.0075">
      <inertial pos="0 0 0" mass="0.08" diaginertia="3e-05 3e-05 4.94e-05"/>
      <joint name="robot/x" type="slide" axis="1 0 0"/>
      <joint name="robot/y" type="slide" axis="0 1 0"/>
      <joint name="robot/yaw"/>
      <geom name="robot/chassis" class="robot/collision" size="0.035" pos="0 0 0.0105"/>
      <geom name="robot/shell" class="robot/visual" size="0.035 0.015" pos="0 0 0.0105" type="cylinder" rgba="0.2 0.55 0.25 1"/>
      <geom name="robot/top" class="robot/visual" size="0.03 0.0005" pos="0 0 0.026" type="cylinder" rgba="0.85 0.85 0.8 1"/>
      <geom name="robot/nose" class="robot/visual" size="0.004 0.004 0.001" pos="0.027 0 0.0265" type="box" rgba="0.9 0.2 0.1 1"/>
      <geom name="robot/left_wheel" class="robot/visual" size="0.0075 0.0015" pos="0 0.026 0" quat="0.707107 -0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
      <geom name="robot/right_wheel" class="robot/visual" size="0.0075 0.0015" pos="0 -0.026 0" quat="0.707107 -0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
      <site name="robot/ir0" class="robot/ir" pos="0.01311 0.03245 0.0105" quat="0.707107 -0.707107 0 0"/>
      <site name="robot/ir1" class="robot/ir" pos="0.0256 0.02387 0.0105" quat="0.707107 -0.5 0.5 0"/>
      <site name="robot/ir2" class="robot/ir" pos="0.0341 0.00787 0.0105" quat="0.707107 -0.122789 0.696364 0"/>
      <site name="robot/ir3" class="robot/ir" pos="0.0341 -0.00787 0.0105" quat="0.707107 0.122789 0.696364 0"/>
      <site name="robot/ir4" class="robot/ir" pos="0.0256 -0.02387 0.0105" quat="0.707107 0.5 0.5 0"/>
      <site name="robot/ir5" class="robot/ir" pos="0.01311 -0.03245 0.0105" quat="0.707107 0.707107 0 0"/>
      <site name="robot/ir6" class="robot/ir" pos="-0.03245 -0.01311 0.0105" quat="0.707107 0.241845 -0.664463 0"/>
      <site name="robot/ir7" class="robot/ir" pos="-0.03245 0.01311 0.0105" quat="0.707107 -0.241845 -0.664463 0"/>
      <site name="robot/drive" size="0.002" group="4"/>
      <site name="robot/bumper" size="0.037 0.0155" pos="0 0 0.0105" type="cylinder" group="5" rgba="1 0 0 0.1"/>
    </body>
  </worldbody>

  <actuator>
    <general name="robot/left" class="robot/khepera" site="robot/drive" gear="125 0 0 0 0 -3.25"/>
    <general name="robot/right" class="robot/khepera" site="robot/drive" gear="125 0 0 0 0 3.25"/>
    <general name="robot/lateral_hold" site="robot/drive" gear="0 125" biastype="affine" gainprm="0" biasprm="0 0 -0.01"/>
  </actuator>

  <sensor>
    <rangefinder site="robot/ir0" name="robot/ir0"/>
    <rangefinder site="robot/ir1" name="robot/ir1"/>
    <rangefinder site="robot/ir2" name="robot/ir2"/>
    <rangefinder site="robot/ir3" name="robot/ir3"/>
    <rangefinder site="robot/ir4" name="robot/ir4"/>
    <rangefinder site="robot/ir5" name="robot/ir5"/>
    <rangefinder site="robot/ir6" name="robot/ir6"/>
    <rangefinder site="robot/ir7" name="robot/ir7"/>
    <touch site="robot/bumper" name="robot/bumper"/>
  </sensor>

  <keyframe>
    <key name="start" qpos="0 0 1.5708"/>
  </keyframe>
</mujoco>
