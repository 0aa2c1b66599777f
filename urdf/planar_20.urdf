<?xml version="1.0"?>
<robot name="planar_20">
  <link name="base"/>
  <link name="link1"/>
  <joint name="j1" type="continuous">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link2"/>
  <joint name="j2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link3"/>
  <joint name="j3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link4"/>
  <joint name="j4" type="continuous">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link5"/>
  <joint name="j5" type="continuous">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link6"/>
  <joint name="j6" type="continuous">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link7"/>
  <joint name="j7" type="continuous">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link8"/>
  <joint name="j8" type="continuous">
    <parent link="link7"/>
    <child link="link8"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link9"/>
  <joint name="j9" type="continuous">
    <parent link="link8"/>
    <child link="link9"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link10"/>
  <joint name="j10" type="continuous">
    <parent link="link9"/>
    <child link="link10"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link11"/>
  <joint name="j11" type="continuous">
    <parent link="link10"/>
    <child link="link11"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link12"/>
  <joint name="j12" type="continuous">
    <parent link="link11"/>
    <child link="link12"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link13"/>
  <joint name="j13" type="continuous">
    <parent link="link12"/>
    <child link="link13"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link14"/>
  <joint name="j14" type="continuous">
    <parent link="link13"/>
    <child link="link14"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link15"/>
  <joint name="j15" type="continuous">
    <parent link="link14"/>
    <child link="link15"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link16"/>
  <joint name="j16" type="continuous">
    <parent link="link15"/>
    <child link="link16"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link17"/>
  <joint name="j17" type="continuous">
    <parent link="link16"/>
    <child link="link17"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link18"/>
  <joint name="j18" type="continuous">
    <parent link="link17"/>
    <child link="link18"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link19"/>
  <joint name="j19" type="continuous">
    <parent link="link18"/>
    <child link="link19"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link20"/>
  <joint name="j20" type="continuous">
    <parent link="link19"/>
    <child link="link20"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed">
    <parent link="link20"/>
    <child link="tip"/>
    <origin xyz="0.05 0 0" rpy="0 0 0"/>
  </joint>
</robot>
