#ee tool
<robot name="arm">
      <link name="root"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="side"/><link name="tool"/>
      <joint name="lift" type="prismatic"><parent link="root"/><child link="l1"/>
        <origin xyz="0.1 0 0.5" rpy="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="shoulder" type="revolute"><parent link="l1"/><child link="l2"/>
        <origin xyz="0 0.2 0" rpy="0.2 0 0"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
      <joint name="elbow" type="continuous"><parent link="l2"/><child link="l3"/>
        <origin xyz="0.4 0 0" rpy="0 0.1 0"/><axis xyz="1 0 1"/></joint>
      <joint name="follow" type="revolute"><parent link="l1"/><child link="side"/>
        <origin xyz="0 -0.2 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
        <mimic joint="shoulder" multiplier="0.5" offset="0.1"/></joint>
      <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.3 0 0.05"/></joint>
    </robot>
