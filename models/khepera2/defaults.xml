<!-- Default classes shared by both Khepera II drive models (see README.md for every number). -->
<mujoco>
  <default>
    <default class="khepera">
      <!-- Motor: velocity servo taking Khepera speed units (1 unit = 8 mm/s of wheel rim). The same
           kv and force limit in both drives give them the same acceleration (see README). -->
      <velocity kv="5e-4" forcelimited="true" forcerange="-4e-4 4e-4" ctrllimited="true" ctrlrange="-127 127"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" density="0"/>
      </default>
      <default class="collision">
        <!-- contype/conaffinity bit 1 (value 2): robot body against maze walls only; contact
             time constant 16 ms (2 x timestep, the stiffest MuJoCo allows) -->
        <geom group="3" contype="2" conaffinity="2" density="0" solref="0.016 1" solimp="0.95 0.99 0.001"/>
      </default>
      <default class="ir">
        <site type="box" size="0.002 0.003 0.001" rgba="0.9 0.1 0.1 1" group="4"/>
      </default>
    </default>
  </default>
</mujoco>
