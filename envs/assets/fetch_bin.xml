<?xml version="1.0" encoding="utf-8"?>
<!--
  rsbench bin scene: Gymnasium-Robotics' FetchPickAndPlace scene (its robot.xml and shared.xml,
  MIT licence, included from the installed package at load time; ${fetch} is replaced by the
  installed asset folder) with an open bin on the table. envs/bin.py moves the bin body to a
  new place each episode. Bin: 12x12 cm inside, 1 cm walls, floor top 1 cm above the table,
  rim 6 cm above the table.
-->
<mujoco>
	<compiler angle="radian" coordinate="local" meshdir="${fetch}/stls/fetch" texturedir="${fetch}/textures"></compiler>
	<option timestep="0.002">
		<flag warmstart="enable"></flag>
	</option>

	<include file="${fetch}/fetch/shared.xml"></include>

	<asset>
		<material name="bin_mat" specular="0.2" shininess="0.2" rgba="0.15 0.4 0.75 1"></material>
	</asset>

	<worldbody>
		<geom name="floor0" pos="0.8 0.75 0" size="0.85 0.7 1" type="plane" condim="3" material="floor_mat"></geom>
		<body name="floor0" pos="0.8 0.75 0">
			<site name="target0" pos="0 0 0.5" size="0.02 0.02 0.02" rgba="1 0 0 0" type="sphere"></site>
		</body>

		<include file="${fetch}/fetch/robot.xml"></include>

		<body pos="1.3 0.75 0.2" name="table0">
			<geom size="0.25 0.35 0.2" type="box" mass="2000" material="table_mat"></geom>
		</body>

		<body name="bin0" pos="1.3 0.75 0.4">
			<geom name="bin_floor" type="box" pos="0 0 0.005" size="0.07 0.07 0.005" material="bin_mat" condim="3"></geom>
			<geom name="bin_wall_px" type="box" pos="0.065 0 0.03" size="0.005 0.07 0.03" material="bin_mat" condim="3"></geom>
			<geom name="bin_wall_nx" type="box" pos="-0.065 0 0.03" size="0.005 0.07 0.03" material="bin_mat" condim="3"></geom>
			<geom name="bin_wall_py" type="box" pos="0 0.065 0.03" size="0.06 0.005 0.03" material="bin_mat" condim="3"></geom>
			<geom name="bin_wall_ny" type="box" pos="0 -0.065 0.03" size="0.06 0.005 0.03" material="bin_mat" condim="3"></geom>
		</body>

		<body name="object0" pos="0.025 0.025 0.025">
			<joint name="object0:joint" type="free" damping="0.01"></joint>
			<geom size="0.025 0.025 0.025" type="box" condim="3" name="object0" material="block_mat" mass="2"></geom>
			<site name="object0" pos="0 0 0" size="0.02 0.02 0.02" rgba="1 0 0 1" type="sphere"></site>
		</body>

		<light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3" castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"></light>
	</worldbody>

	<actuator>
		<position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:l_gripper_finger_joint" kp="30000" name="robot0:l_gripper_finger_joint" user="1"></position>
		<position ctrllimited="true" ctrlrange="0 0.2" joint="robot0:r_gripper_finger_joint" kp="30000" name="robot0:r_gripper_finger_joint" user="1"></position>
	</actuator>
</mujoco>
