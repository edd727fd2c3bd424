<?xml version="1.0" encoding="utf-8"?>
<!--
  rsbench maze scene: the Fetch robot of Gymnasium-Robotics (its robot.xml and shared.xml,
  MIT licence, included from the installed package at load time) over a table with a 10x10
  grid of wall cells. ${fetch} is replaced by the installed asset folder, ${walls} by one box
  geom per grid cell (envs/_maze.py writes them and switches on, each episode, the cells of
  its layout), ${border} by the four fixed walls around the grid.
-->
<mujoco>
	<compiler angle="radian" coordinate="local" meshdir="${fetch}/stls/fetch" texturedir="${fetch}/textures"></compiler>
	<option timestep="0.002">
		<flag warmstart="enable"></flag>
	</option>

	<include file="${fetch}/fetch/shared.xml"></include>
	<!-- A narrow free camera from far above: little parallax between gripper and walls. -->
	<visual><global fovy="20"></global></visual>

	<asset>
		<texture name="grid_tex" type="2d" builtin="checker" rgb1="0.86 0.86 0.86" rgb2="0.95 0.95 0.95" width="64" height="64"></texture>
		<material name="grid_mat" texture="grid_tex" texrepeat="5 5" specular="0" shininess="0"></material>
		<material name="wall_mat" specular="0.1" shininess="0.1" rgba="0.55 0.27 0.07 1"></material>
		<material name="border_mat" specular="0.1" shininess="0.1" rgba="0.25 0.25 0.3 1"></material>
	</asset>

	<worldbody>
		<geom name="floor0" pos="0.8 0.75 0" size="0.85 0.7 1" type="plane" condim="3" material="floor_mat"></geom>
		<body name="floor0" pos="0.8 0.75 0">
			<site name="target0" pos="0 0 0.5" size="0.02 0.001" rgba="0.1 0.8 0.1 1" type="cylinder"></site>
		</body>

		<include file="${fetch}/fetch/robot.xml"></include>

		<body pos="1.3 0.75 0.2" name="table0">
			<geom size="0.3 0.3 0.2" type="box" mass="2000" material="table_mat"></geom>
		</body>
		<!-- The grid's checker pattern, one square a cell; visual only (a plane would collide everywhere). -->
		<geom name="grid_plane" type="plane" pos="1.3 0.75 0.4005" size="0.25 0.25 0.01" material="grid_mat" contype="0" conaffinity="0"></geom>
${border}
${walls}
		<light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3" castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"></light>
	</worldbody>
</mujoco>
