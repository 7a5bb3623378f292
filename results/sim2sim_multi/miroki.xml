<mujoco model="miroki">
  <compiler angle="radian"/>

  <option timestep="0.005" integrator="implicitfast">
    <flag multiccd="disable"/>
  </option>

  <worldbody>
    <geom name="ground_plane_2800" size="5 5 5" type="plane" contype="11" conaffinity="16777204" rgba="0 0.3 0.6 1"/>
    <body name="_miroki_base" pos="0 0 0.32" simple="false">
      <inertial pos="0 0 0" mass="9" diaginertia="0.0654 0.0654 0.1014"/>
      <joint name="joint_1" type="free"/>
      <geom name="/miroki/base/collision_0_12" size="0.13 0.13 0.07" type="box" contype="32" conaffinity="16776897"/>
      <body name="_miroki_ball" pos="0 0 -0.2" simple="false">
        <inertial pos="0 0 0" mass="3" diaginertia="0.01728 0.01728 0.01728"/>
        <joint name="_miroki_joints_ball_joint" type="ball" damping="0.05" limited="false"/>
        <geom name="/miroki/ball/collision_0_0" size="0.12" contype="0" conaffinity="16777161"/>
      </body>
      <body name="_miroki_omniwheel_0" pos="0 0.109602 -0.090398" simple="false">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000147 0.000147 0.000147"/>
        <joint name="_miroki_joints_omniwheel_0_joint" range="-5.72958e+11 5.72958e+11" actuatorfrcrange="-1000000 1000000" armature="0.001" damping="0.01" axis="-5.96046e-08 -0.707107 0.707107" limited="false" actuatorfrclimited="true"/>
        <geom name="/miroki/omniwheel_0/collision_0_1" size="0.035" contype="0" conaffinity="16777175"/>
      </body>
      <body name="_miroki_omniwheel_1" pos="-0.094918 -0.054801 -0.090398" simple="false">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000147 0.000147 0.000147"/>
        <joint name="_miroki_joints_omniwheel_1_joint" range="-5.72958e+11 5.72958e+11" actuatorfrcrange="-1000000 1000000" armature="0.001" damping="0.01" axis="0.612372 0.353553 0.707107" limited="false" actuatorfrclimited="true"/>
        <geom name="/miroki/omniwheel_1/collision_0_2" size="0.035" contype="6" conaffinity="16777169"/>
      </body>
      <body name="_miroki_omniwheel_2" pos="0.094918 -0.054801 -0.090398" simple="false">
        <inertial pos="0 0 0" mass="0.3" diaginertia="0.000147 0.000147 0.000147"/>
        <joint name="_miroki_joints_omniwheel_2_joint" range="-5.72958e+11 5.72958e+11" actuatorfrcrange="-1000000 1000000" armature="0.001" damping="0.01" axis="-0.612372 0.353553 0.707107" limited="false" actuatorfrclimited="true"/>
        <geom name="/miroki/omniwheel_2/collision_0_3" size="0.035" contype="18" conaffinity="16777157"/>
      </body>
      <body name="_miroki_torso" pos="0 0 0.34" simple="false">
        <inertial pos="0 0 0" mass="8.83" diaginertia="0.255572 0.255572 0.0916962"/>
        <geom name="/miroki/torso/collision_0_15" size="0.15 0.16" type="capsule" contype="266" conaffinity="16772117"/>
        <body name="_miroki_l_shoulder_sagittal_link" pos="0 0.215 0.2" simple="false">
          <inertial pos="0 0 0" mass="0.45" diaginertia="0.0005445 0.0005445 0.0005445"/>
          <joint name="_miroki_joints_l_shoulder_sagittal" solreflimit="0.478189 0.0323359" range="-1.0472 3.14159" actuatorfrcrange="-40 40" armature="0.04" frictionloss="0.3" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
          <geom name="/miroki/l_shoulder_sagittal_link/collision_0_9" size="0.055" contype="4106" conaffinity="16748277"/>
          <body name="_miroki_l_shoulder_frontal_link" simple="false">
            <inertial pos="0 0 -0.045" mass="0.35" diaginertia="0.000485392 0.000485392 0.00031185"/>
            <joint name="_miroki_joints_l_shoulder_frontal" solreflimit="0.973499 0.022663" range="0 2.79253" actuatorfrcrange="-40 40" armature="0.04" frictionloss="0.3" axis="1 0 0" limited="true" actuatorfrclimited="true"/>
            <geom name="/miroki/l_shoulder_frontal_link/collision_0_22" size="0.045 0.02" pos="0 0 -0.045" type="capsule" contype="8202" conaffinity="16748533"/>
            <body name="_miroki_l_upper_arm" simple="false">
              <inertial pos="0 0 -0.135" mass="0.85" diaginertia="0.00362328 0.00362328 0.000811447"/>
              <joint name="_miroki_joints_l_shoulder_transversal" solreflimit="0.0859591 0.0762674" range="-1.5708 1.5708" actuatorfrcrange="-25 25" armature="0.02" frictionloss="0.2" axis="1.19209e-07 0 1" limited="true" actuatorfrclimited="true"/>
              <geom name="/miroki/l_upper_arm/collision_0_23" size="0.045 0.075" pos="0 0 -0.135" type="capsule" contype="16394" conaffinity="16486389"/>
              <body name="_miroki_l_forearm" pos="0 0 -0.24" simple="false">
                <inertial pos="0 0 -0.1" mass="0.6" diaginertia="0.00207006 0.00207006 0.000410177"/>
                <joint name="_miroki_joints_l_elbow" solreflimit="0.125505 0.0631181" range="0 2.35619" actuatorfrcrange="-25 25" armature="0.02" frictionloss="0.2" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                <geom name="/miroki/l_forearm/collision_0_24" size="0.038 0.07" pos="0 0 -0.1" type="capsule" contype="262154" conaffinity="16367605"/>
                <body name="_miroki_l_wrist_1_link" pos="0 0 -0.2" simple="false">
                  <inertial pos="0 0 0" mass="0.12" diaginertia="4.9152e-05 4.9152e-05 4.9152e-05"/>
                  <joint name="_miroki_joints_l_wrist_1" solreflimit="0.0211458 0.15377" range="-1.5708 1.5708" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="1.19209e-07 0 1" limited="true" actuatorfrclimited="true"/>
                  <geom name="/miroki/l_wrist_1_link/collision_0_10" size="0.032" contype="131082" conaffinity="16383989"/>
                  <body name="_miroki_l_wrist_2_link" simple="false">
                    <inertial pos="0 0 -0.01" mass="0.12" diaginertia="4.32e-05 4.32e-05 4.32e-05"/>
                    <joint name="_miroki_joints_l_wrist_2" solreflimit="0.0268716 0.136407" range="-1.0472 1.0472" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                    <geom name="/miroki/l_wrist_2_link/collision_0_11" size="0.03" pos="0 0 -0.01" contype="10" conaffinity="16383989"/>
                    <body name="_miroki_l_hand" simple="false">
                      <inertial pos="0 0 -0.055" mass="0.3" diaginertia="0.0002349 0.000325 0.0001549"/>
                      <joint name="_miroki_joints_l_wrist_3" solreflimit="0.0283801 0.132733" range="-0.785398 0.785398" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="1 0 0" limited="true" actuatorfrclimited="true"/>
                      <geom name="/miroki/l_hand/collision_0_14" size="0.035 0.018 0.045" pos="0 0 -0.055" type="box" contype="10" conaffinity="16383989"/>
                      <body name="_miroki_l_finger_0" pos="0.022 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_l_finger_0_joint" solreflimit="0.000938059 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/l_finger_0/collision_0_25" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="10" conaffinity="16777205"/>
                      </body>
                      <body name="_miroki_l_finger_1" pos="0 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_l_finger_1_joint" solreflimit="0.000938059 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/l_finger_1/collision_0_26" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="10" conaffinity="16777205"/>
                      </body>
                      <body name="_miroki_l_finger_2" pos="-0.022 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_l_finger_2_joint" solreflimit="0.000938059 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/l_finger_2/collision_0_27" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="10" conaffinity="16777205"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
        <body name="_miroki_neck_link" pos="0 0 0.27" simple="false">
          <inertial pos="0 0 0" mass="0.25" diaginertia="0.00016 0.00016 0.00016"/>
          <joint name="_miroki_joints_neck_link_joint" solreflimit="0.0819007 0.0781342" stiffness="60" range="-1.0472 1.0472" actuatorfrcrange="-1000000 1000000" armature="0.01" damping="1.5" axis="1.19209e-07 0 1" limited="true" actuatorfrclimited="true"/>
          <geom name="/miroki/neck_link/collision_0_4" size="0.04" contype="74" conaffinity="16776757"/>
          <body name="_miroki_head" pos="0 0 0.04" simple="false">
            <inertial pos="0 0 0.07" mass="2.2" diaginertia="0.010648 0.010648 0.010648"/>
            <joint name="_miroki_joints_head_joint" solreflimit="0.107991 0.0680441" stiffness="80" range="-0.436332 0.436332" actuatorfrcrange="-1000000 1000000" armature="0.01" damping="2" axis="1.19209e-07 1 0" limited="true" actuatorfrclimited="true"/>
            <geom name="/miroki/head/collision_0_5" size="0.11" pos="0 0 0.07" contype="138" conaffinity="16776757"/>
          </body>
        </body>
        <body name="_miroki_r_shoulder_sagittal_link" pos="0 -0.215 0.2" simple="false">
          <inertial pos="0 0 0" mass="0.45" diaginertia="0.0005445 0.0005445 0.0005445"/>
          <joint name="_miroki_joints_r_shoulder_sagittal" solreflimit="0.478189 0.0323359" range="-1.0472 3.14159" actuatorfrcrange="-40 40" armature="0.04" frictionloss="0.3" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
          <geom name="/miroki/r_shoulder_sagittal_link/collision_0_6" size="0.055" contype="522" conaffinity="16773365"/>
          <body name="_miroki_r_shoulder_frontal_link" simple="false">
            <inertial pos="0 0 -0.045" mass="0.35" diaginertia="0.000485392 0.000485392 0.00031185"/>
            <joint name="_miroki_joints_r_shoulder_frontal" solreflimit="0.973499 0.022663" range="0 2.79253" actuatorfrcrange="-40 40" armature="0.04" frictionloss="0.3" axis="-1 0 0" limited="true" actuatorfrclimited="true"/>
            <geom name="/miroki/r_shoulder_frontal_link/collision_0_16" size="0.045 0.02" pos="0 0 -0.045" type="capsule" contype="1034" conaffinity="16773621"/>
            <body name="_miroki_r_upper_arm" simple="false">
              <inertial pos="0 0 -0.135" mass="0.85" diaginertia="0.00362328 0.00362328 0.000811447"/>
              <joint name="_miroki_joints_r_shoulder_transversal" solreflimit="0.0859591 0.0762674" range="-1.5708 1.5708" actuatorfrcrange="-25 25" armature="0.02" frictionloss="0.2" axis="1.19209e-07 0 -1" limited="true" actuatorfrclimited="true"/>
              <geom name="/miroki/r_upper_arm/collision_0_17" size="0.045 0.075" pos="0 0 -0.135" type="capsule" contype="2058" conaffinity="16708085"/>
              <body name="_miroki_r_forearm" pos="0 0 -0.24" simple="false">
                <inertial pos="0 0 -0.1" mass="0.6" diaginertia="0.00207006 0.00207006 0.000410177"/>
                <joint name="_miroki_joints_r_elbow" solreflimit="0.125506 0.0631181" range="0 2.35619" actuatorfrcrange="-25 25" armature="0.02" frictionloss="0.2" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                <geom name="/miroki/r_forearm/collision_0_18" size="0.038 0.07" pos="0 0 -0.1" type="capsule" contype="65546" conaffinity="15103989"/>
                <body name="_miroki_r_wrist_1_link" pos="0 0 -0.2" simple="false">
                  <inertial pos="0 0 0" mass="0.12" diaginertia="4.9152e-05 4.9152e-05 4.9152e-05"/>
                  <joint name="_miroki_joints_r_wrist_1" solreflimit="0.0211458 0.15377" range="-1.5708 1.5708" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="1.19209e-07 0 -1" limited="true" actuatorfrclimited="true"/>
                  <geom name="/miroki/r_wrist_1_link/collision_0_7" size="0.032" contype="32778" conaffinity="15106037"/>
                  <body name="_miroki_r_wrist_2_link" simple="false">
                    <inertial pos="0 0 -0.01" mass="0.12" diaginertia="4.32e-05 4.32e-05 4.32e-05"/>
                    <joint name="_miroki_joints_r_wrist_2" solreflimit="0.0268716 0.136407" range="-1.0472 1.0472" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="1.19209e-07 -1 0" limited="true" actuatorfrclimited="true"/>
                    <geom name="/miroki/r_wrist_2_link/collision_0_8" size="0.03" pos="0 0 -0.01" contype="524298" conaffinity="425973"/>
                    <body name="_miroki_r_hand" simple="false">
                      <inertial pos="0 0 -0.055" mass="0.3" diaginertia="0.0002349 0.000325 0.0001549"/>
                      <joint name="_miroki_joints_r_wrist_3" solreflimit="0.0283801 0.132733" range="-0.785398 0.785398" actuatorfrcrange="-6 6" armature="0.005" frictionloss="0.05" axis="-1 0 0" limited="true" actuatorfrclimited="true"/>
                      <geom name="/miroki/r_hand/collision_0_13" size="0.035 0.018 0.045" pos="0 0 -0.055" type="box" contype="1048586" conaffinity="425973"/>
                      <body name="_miroki_r_finger_0" pos="0.022 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_r_finger_0_joint" solreflimit="0.000938059 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/r_finger_0/collision_0_19" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="2097162" conaffinity="524277"/>
                      </body>
                      <body name="_miroki_r_finger_1" pos="0 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_r_finger_1_joint" solreflimit="0.00093806 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/r_finger_1/collision_0_20" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="4194314" conaffinity="524277"/>
                      </body>
                      <body name="_miroki_r_finger_2" pos="-0.022 0 -0.1" simple="false">
                        <inertial pos="0 0 -0.027" mass="0.04" diaginertia="8.6265e-06 8.6265e-06 1.539e-06"/>
                        <joint name="_miroki_joints_r_finger_2_joint" solreflimit="0.000938059 0.730079" stiffness="0.8" range="0 1.5708" actuatorfrcrange="-1000000 1000000" armature="0.0002" damping="0.02" axis="1.19209e-07 1 0" limited="true" actuatorfrclimited="true"/>
                        <geom name="/miroki/r_finger_2/collision_0_21" size="0.009 0.018" pos="0 0 -0.027" type="capsule" contype="8388618" conaffinity="524277"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="_miroki_base" body2="_miroki_ball"/>
    <exclude body1="_miroki_base" body2="_miroki_omniwheel_0"/>
    <exclude body1="_miroki_base" body2="_miroki_omniwheel_1"/>
    <exclude body1="_miroki_base" body2="_miroki_omniwheel_2"/>
    <exclude body1="_miroki_base" body2="_miroki_torso"/>
    <exclude body1="_miroki_ball" body2="_miroki_omniwheel_0"/>
    <exclude body1="_miroki_ball" body2="_miroki_omniwheel_1"/>
    <exclude body1="_miroki_ball" body2="_miroki_omniwheel_2"/>
    <exclude body1="_miroki_torso" body2="_miroki_l_shoulder_sagittal_link"/>
    <exclude body1="_miroki_torso" body2="_miroki_neck_link"/>
    <exclude body1="_miroki_torso" body2="_miroki_head"/>
    <exclude body1="_miroki_torso" body2="_miroki_r_shoulder_sagittal_link"/>
    <exclude body1="_miroki_l_shoulder_sagittal_link" body2="_miroki_l_shoulder_frontal_link"/>
    <exclude body1="_miroki_l_shoulder_sagittal_link" body2="_miroki_l_upper_arm"/>
    <exclude body1="_miroki_l_shoulder_frontal_link" body2="_miroki_l_upper_arm"/>
    <exclude body1="_miroki_l_upper_arm" body2="_miroki_l_forearm"/>
    <exclude body1="_miroki_l_forearm" body2="_miroki_l_wrist_1_link"/>
    <exclude body1="_miroki_l_forearm" body2="_miroki_l_wrist_2_link"/>
    <exclude body1="_miroki_l_forearm" body2="_miroki_l_hand"/>
    <exclude body1="_miroki_l_wrist_1_link" body2="_miroki_l_wrist_2_link"/>
    <exclude body1="_miroki_l_wrist_1_link" body2="_miroki_l_hand"/>
    <exclude body1="_miroki_l_wrist_2_link" body2="_miroki_l_hand"/>
    <exclude body1="_miroki_l_wrist_2_link" body2="_miroki_l_finger_0"/>
    <exclude body1="_miroki_l_wrist_2_link" body2="_miroki_l_finger_1"/>
    <exclude body1="_miroki_l_wrist_2_link" body2="_miroki_l_finger_2"/>
    <exclude body1="_miroki_l_hand" body2="_miroki_l_finger_0"/>
    <exclude body1="_miroki_l_hand" body2="_miroki_l_finger_1"/>
    <exclude body1="_miroki_l_hand" body2="_miroki_l_finger_2"/>
    <exclude body1="_miroki_l_finger_0" body2="_miroki_l_finger_1"/>
    <exclude body1="_miroki_l_finger_0" body2="_miroki_l_finger_2"/>
    <exclude body1="_miroki_l_finger_1" body2="_miroki_l_finger_2"/>
    <exclude body1="_miroki_neck_link" body2="_miroki_head"/>
    <exclude body1="_miroki_r_shoulder_sagittal_link" body2="_miroki_r_shoulder_frontal_link"/>
    <exclude body1="_miroki_r_shoulder_sagittal_link" body2="_miroki_r_upper_arm"/>
    <exclude body1="_miroki_r_shoulder_frontal_link" body2="_miroki_r_upper_arm"/>
    <exclude body1="_miroki_r_upper_arm" body2="_miroki_r_forearm"/>
    <exclude body1="_miroki_r_forearm" body2="_miroki_r_wrist_1_link"/>
    <exclude body1="_miroki_r_forearm" body2="_miroki_r_wrist_2_link"/>
    <exclude body1="_miroki_r_forearm" body2="_miroki_r_hand"/>
    <exclude body1="_miroki_r_wrist_1_link" body2="_miroki_r_wrist_2_link"/>
    <exclude body1="_miroki_r_wrist_1_link" body2="_miroki_r_hand"/>
    <exclude body1="_miroki_r_wrist_2_link" body2="_miroki_r_hand"/>
    <exclude body1="_miroki_r_wrist_2_link" body2="_miroki_r_finger_0"/>
    <exclude body1="_miroki_r_wrist_2_link" body2="_miroki_r_finger_1"/>
    <exclude body1="_miroki_r_wrist_2_link" body2="_miroki_r_finger_2"/>
    <exclude body1="_miroki_r_hand" body2="_miroki_r_finger_0"/>
    <exclude body1="_miroki_r_hand" body2="_miroki_r_finger_1"/>
    <exclude body1="_miroki_r_hand" body2="_miroki_r_finger_2"/>
    <exclude body1="_miroki_r_finger_0" body2="_miroki_r_finger_1"/>
    <exclude body1="_miroki_r_finger_0" body2="_miroki_r_finger_2"/>
    <exclude body1="_miroki_r_finger_1" body2="_miroki_r_finger_2"/>
  </contact>

  <actuator>
    <general joint="_miroki_joints_l_shoulder_sagittal" biastype="affine" gainprm="150" biasprm="0 -150 -6"/>
    <general joint="_miroki_joints_l_shoulder_frontal" biastype="affine" gainprm="150" biasprm="0 -150 -6"/>
    <general joint="_miroki_joints_l_shoulder_transversal" biastype="affine" gainprm="80" biasprm="0 -80 -3"/>
    <general joint="_miroki_joints_l_elbow" biastype="affine" gainprm="80" biasprm="0 -80 -3"/>
    <general joint="_miroki_joints_l_wrist_1" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
    <general joint="_miroki_joints_l_wrist_2" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
    <general joint="_miroki_joints_l_wrist_3" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
    <general joint="_miroki_joints_r_shoulder_sagittal" biastype="affine" gainprm="150" biasprm="0 -150 -6"/>
    <general joint="_miroki_joints_r_shoulder_frontal" biastype="affine" gainprm="150" biasprm="0 -150 -6"/>
    <general joint="_miroki_joints_r_shoulder_transversal" biastype="affine" gainprm="80" biasprm="0 -80 -3"/>
    <general joint="_miroki_joints_r_elbow" biastype="affine" gainprm="80" biasprm="0 -80 -3"/>
    <general joint="_miroki_joints_r_wrist_1" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
    <general joint="_miroki_joints_r_wrist_2" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
    <general joint="_miroki_joints_r_wrist_3" biastype="affine" gainprm="15" biasprm="0 -15 -0.4"/>
  </actuator>
</mujoco>
