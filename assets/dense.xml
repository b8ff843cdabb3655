<mujoco model="dense">
  <!-- mjflock gallery: the paper's task with twice the obstacles, 20 (10 round, 10 square) of diameter / side 2.5-4.5, in a wider middle area. Units: 1 unit = 1 m; one env step = one MuJoCo timestep. -->
  <compiler angle="degree" autolimits="true"/>
  <option timestep="1" integrator="Euler" gravity="0 0 0">
    <flag contact="disable" gravity="disable"/>
  </option>
  <custom>
    <numeric name="map_size" data="36"/>
    <numeric name="obstacle_area" data="14"/>
    <numeric name="obstacle_size_range" data="2.5 4.5"/>
    <numeric name="start_area" data="2"/>
    <numeric name="start_radius" data="1.5"/>
    <numeric name="target_margin" data="2"/>
  </custom>
  <asset>
    <material name="floor" rgba="0.92 0.92 0.90 1"/>
    <material name="obstacle" rgba="0.45 0.45 0.48 1"/>
    <material name="wall" rgba="0.30 0.30 0.32 1"/>
    <material name="agent" rgba="0.15 0.45 0.85 1"/>
    <material name="target" rgba="0.85 0.15 0.15 1"/>
  </asset>
  <default>
    <default class="agent">
      <geom type="sphere" size="0.2" mass="1" material="agent" group="1"/>
      <joint type="slide" damping="0" limited="false"/>
      <site type="sphere" size="0.02" rgba="1 1 0 0.5" group="3"/>
    </default>
    <default class="obstacle">
      <geom material="obstacle" group="0"/>
    </default>
    <default class="wall">
      <geom type="box" material="wall" group="0"/>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="19 19 0.1" material="floor" group="2"/>
    <geom name="wall_east" class="wall" pos="18.5 0 1" size="0.5 19 1"/>
    <geom name="wall_west" class="wall" pos="-18.5 0 1" size="0.5 19 1"/>
    <geom name="wall_north" class="wall" pos="0 18.5 1" size="19 0.5 1"/>
    <geom name="wall_south" class="wall" pos="0 -18.5 1" size="19 0.5 1"/>
    <site name="target" type="cylinder" pos="0 16 0.01" size="0.2 0.01" material="target"/>
    <body name="obstacle_round0" pos="-12.6 7 1" childclass="obstacle">
      <geom name="obstacle_round0" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round1" pos="-9.8 7 1" childclass="obstacle">
      <geom name="obstacle_round1" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round2" pos="-7 7 1" childclass="obstacle">
      <geom name="obstacle_round2" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round3" pos="-4.2 7 1" childclass="obstacle">
      <geom name="obstacle_round3" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round4" pos="-1.4 7 1" childclass="obstacle">
      <geom name="obstacle_round4" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round5" pos="1.4 7 1" childclass="obstacle">
      <geom name="obstacle_round5" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round6" pos="4.2 7 1" childclass="obstacle">
      <geom name="obstacle_round6" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round7" pos="7 7 1" childclass="obstacle">
      <geom name="obstacle_round7" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round8" pos="9.8 7 1" childclass="obstacle">
      <geom name="obstacle_round8" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_round9" pos="12.6 7 1" childclass="obstacle">
      <geom name="obstacle_round9" type="capsule" size="1.75 1"/>
    </body>
    <body name="obstacle_square0" pos="-12.6 -7 1" childclass="obstacle">
      <geom name="obstacle_square0" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square1" pos="-9.8 -7 1" childclass="obstacle">
      <geom name="obstacle_square1" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square2" pos="-7 -7 1" childclass="obstacle">
      <geom name="obstacle_square2" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square3" pos="-4.2 -7 1" childclass="obstacle">
      <geom name="obstacle_square3" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square4" pos="-1.4 -7 1" childclass="obstacle">
      <geom name="obstacle_square4" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square5" pos="1.4 -7 1" childclass="obstacle">
      <geom name="obstacle_square5" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square6" pos="4.2 -7 1" childclass="obstacle">
      <geom name="obstacle_square6" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square7" pos="7 -7 1" childclass="obstacle">
      <geom name="obstacle_square7" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square8" pos="9.8 -7 1" childclass="obstacle">
      <geom name="obstacle_square8" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="obstacle_square9" pos="12.6 -7 1" childclass="obstacle">
      <geom name="obstacle_square9" type="box" size="1.75 1.75 1"/>
    </body>
    <body name="agent0" pos="-0.8 0 0.2" childclass="agent">
      <joint name="agent0_x" axis="1 0 0"/>
      <joint name="agent0_y" axis="0 1 0"/>
      <geom name="agent0"/>
      <site name="agent0_rf0" zaxis="6.12323e-17 -1 0"/>
      <site name="agent0_rf1" zaxis="0.5 -0.866025 0"/>
      <site name="agent0_rf2" zaxis="0.866025 -0.5 0"/>
      <site name="agent0_rf3" zaxis="1 0 0"/>
      <site name="agent0_rf4" zaxis="0.866025 0.5 0"/>
      <site name="agent0_rf5" zaxis="0.5 0.866025 0"/>
      <site name="agent0_rf6" zaxis="6.12323e-17 1 0"/>
    </body>
    <body name="agent1" pos="0 0 0.2" childclass="agent">
      <joint name="agent1_x" axis="1 0 0"/>
      <joint name="agent1_y" axis="0 1 0"/>
      <geom name="agent1"/>
      <site name="agent1_rf0" zaxis="6.12323e-17 -1 0"/>
      <site name="agent1_rf1" zaxis="0.5 -0.866025 0"/>
      <site name="agent1_rf2" zaxis="0.866025 -0.5 0"/>
      <site name="agent1_rf3" zaxis="1 0 0"/>
      <site name="agent1_rf4" zaxis="0.866025 0.5 0"/>
      <site name="agent1_rf5" zaxis="0.5 0.866025 0"/>
      <site name="agent1_rf6" zaxis="6.12323e-17 1 0"/>
    </body>
    <body name="agent2" pos="0.8 0 0.2" childclass="agent">
      <joint name="agent2_x" axis="1 0 0"/>
      <joint name="agent2_y" axis="0 1 0"/>
      <geom name="agent2"/>
      <site name="agent2_rf0" zaxis="6.12323e-17 -1 0"/>
      <site name="agent2_rf1" zaxis="0.5 -0.866025 0"/>
      <site name="agent2_rf2" zaxis="0.866025 -0.5 0"/>
      <site name="agent2_rf3" zaxis="1 0 0"/>
      <site name="agent2_rf4" zaxis="0.866025 0.5 0"/>
      <site name="agent2_rf5" zaxis="0.5 0.866025 0"/>
      <site name="agent2_rf6" zaxis="6.12323e-17 1 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="agent0_x" joint="agent0_x" gear="1" ctrlrange="-1 1"/>
    <motor name="agent0_y" joint="agent0_y" gear="1" ctrlrange="-1 1"/>
    <motor name="agent1_x" joint="agent1_x" gear="1" ctrlrange="-1 1"/>
    <motor name="agent1_y" joint="agent1_y" gear="1" ctrlrange="-1 1"/>
    <motor name="agent2_x" joint="agent2_x" gear="1" ctrlrange="-1 1"/>
    <motor name="agent2_y" joint="agent2_y" gear="1" ctrlrange="-1 1"/>
  </actuator>
  <sensor>
    <rangefinder name="agent0_rf0" site="agent0_rf0" cutoff="5"/>
    <rangefinder name="agent0_rf1" site="agent0_rf1" cutoff="5"/>
    <rangefinder name="agent0_rf2" site="agent0_rf2" cutoff="5"/>
    <rangefinder name="agent0_rf3" site="agent0_rf3" cutoff="5"/>
    <rangefinder name="agent0_rf4" site="agent0_rf4" cutoff="5"/>
    <rangefinder name="agent0_rf5" site="agent0_rf5" cutoff="5"/>
    <rangefinder name="agent0_rf6" site="agent0_rf6" cutoff="5"/>
    <rangefinder name="agent1_rf0" site="agent1_rf0" cutoff="5"/>
    <rangefinder name="agent1_rf1" site="agent1_rf1" cutoff="5"/>
    <rangefinder name="agent1_rf2" site="agent1_rf2" cutoff="5"/>
    <rangefinder name="agent1_rf3" site="agent1_rf3" cutoff="5"/>
    <rangefinder name="agent1_rf4" site="agent1_rf4" cutoff="5"/>
    <rangefinder name="agent1_rf5" site="agent1_rf5" cutoff="5"/>
    <rangefinder name="agent1_rf6" site="agent1_rf6" cutoff="5"/>
    <rangefinder name="agent2_rf0" site="agent2_rf0" cutoff="5"/>
    <rangefinder name="agent2_rf1" site="agent2_rf1" cutoff="5"/>
    <rangefinder name="agent2_rf2" site="agent2_rf2" cutoff="5"/>
    <rangefinder name="agent2_rf3" site="agent2_rf3" cutoff="5"/>
    <rangefinder name="agent2_rf4" site="agent2_rf4" cutoff="5"/>
    <rangefinder name="agent2_rf5" site="agent2_rf5" cutoff="5"/>
    <rangefinder name="agent2_rf6" site="agent2_rf6" cutoff="5"/>
  </sensor>
</mujoco>
