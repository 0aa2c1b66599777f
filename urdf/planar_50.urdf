<?xml version="1.0"?>
<robot name="planar_50">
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
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link3"/>
  <joint name="j3" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link4"/>
  <joint name="j4" type="continuous">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link5"/>
  <joint name="j5" type="continuous">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link6"/>
  <joint name="j6" type="continuous">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link7"/>
  <joint name="j7" type="continuous">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link8"/>
  <joint name="j8" type="continuous">
    <parent link="link7"/>
    <child link="link8"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link9"/>
  <joint name="j9" type="continuous">
    <parent link="link8"/>
    <child link="link9"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link10"/>
  <joint name="j10" type="continuous">
    <parent link="link9"/>
    <child link="link10"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link11"/>
  <joint name="j11" type="continuous">
    <parent link="link10"/>
    <child link="link11"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link12"/>
  <joint name="j12" type="continuous">
    <parent link="link11"/>
    <child link="link12"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link13"/>
  <joint name="j13" type="continuous">
    <parent link="link12"/>
    <child link="link13"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link14"/>
  <joint name="j14" type="continuous">
    <parent link="link13"/>
    <child link="link14"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link15"/>
  <joint name="j15" type="continuous">
    <parent link="link14"/>
    <child link="link15"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link16"/>
  <joint name="j16" type="continuous">
    <parent link="link15"/>
    <child link="link16"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link17"/>
  <joint name="j17" type="continuous">
    <parent link="link16"/>
    <child link="link17"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link18"/>
  <joint name="j18" type="continuous">
    <parent link="link17"/>
    <child link="link18"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link19"/>
  <joint name="j19" type="continuous">
    <parent link="link18"/>
    <child link="link19"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link20"/>
  <joint name="j20" type="continuous">
    <parent link="link19"/>
    <child link="link20"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link21"/>
  <joint name="j21" type="continuous">
    <parent link="link20"/>
    <child link="link21"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link22"/>
  <joint name="j22" type="continuous">
    <parent link="link21"/>
    <child link="link22"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link23"/>
  <joint name="j23" type="continuous">
    <parent link="link22"/>
    <child link="link23"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link24"/>
  <joint name="j24" type="continuous">
    <parent link="link23"/>
    <child link="link24"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link25"/>
  <joint name="j25" type="continuous">
    <parent link="link24"/>
    <child link="link25"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link26"/>
  <joint name="j26" type="continuous">
    <parent link="link25"/>
    <child link="link26"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link27"/>
  <joint name="j27" type="continuous">
    <parent link="link26"/>
    <child link="link27"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link28"/>
  <joint name="j28" type="continuous">
    <parent link="link27"/>
    <child link="link28"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link29"/>
  <joint name="j29" type="continuous">
    <parent link="link28"/>
    <child link="link29"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link30"/>
  <joint name="j30" type="continuous">
    <parent link="link29"/>
    <child link="link30"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link31"/>
  <joint name="j31" type="continuous">
    <parent link="link30"/>
    <child link="link31"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link32"/>
  <joint name="j32" type="continuous">
    <parent link="link31"/>
    <child link="link32"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link33"/>
  <joint name="j33" type="continuous">
    <parent link="link32"/>
    <child link="link33"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link34"/>
  <joint name="j34" type="continuous">
    <parent link="link33"/>
    <child link="link34"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link35"/>
  <joint name="j35" type="continuous">
    <parent link="link34"/>
    <child link="link35"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link36"/>
  <joint name="j36" type="continuous">
    <parent link="link35"/>
    <child link="link36"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link37"/>
  <joint name="j37" type="continuous">
    <parent link="link36"/>
    <child link="link37"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link38"/>
  <joint name="j38" type="continuous">
    <parent link="link37"/>
    <child link="link38"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link39"/>
  <joint name="j39" type="continuous">
    <parent link="link38"/>
    <child link="link39"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link40"/>
  <joint name="j40" type="continuous">
    <parent link="link39"/>
    <child link="link40"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link41"/>
  <joint name="j41" type="continuous">
    <parent link="link40"/>
    <child link="link41"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link42"/>
  <joint name="j42" type="continuous">
    <parent link="link41"/>
    <child link="link42"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link43"/>
  <joint name="j43" type="continuous">
    <parent link="link42"/>
    <child link="link43"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link44"/>
  <joint name="j44" type="continuous">
    <parent link="link43"/>
    <child link="link44"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link45"/>
  <joint name="j45" type="continuous">
    <parent link="link44"/>
    <child link="link45"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link46"/>
  <joint name="j46" type="continuous">
    <parent link="link45"/>
    <child link="link46"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link47"/>
  <joint name="j47" type="continuous">
    <parent link="link46"/>
    <child link="link47"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link48"/>
  <joint name="j48" type="continuous">
    <parent link="link47"/>
    <child link="link48"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link49"/>
  <joint name="j49" type="continuous">
    <parent link="link48"/>
    <child link="link49"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="link50"/>
  <joint name="j50" type="continuous">
    <parent link="link49"/>
    <child link="link50"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>
  <link name="tip"/>
  <joint name="tip_joint" type="fixed">
    <parent link="link50"/>
    <child link="tip"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/>
  </joint>
</robot>
