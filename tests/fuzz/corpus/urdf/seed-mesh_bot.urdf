#ee hand
<?xml version="1.0"?>
<!-- A one-joint robot whose collision geometry is two meshes: a relative path and a package:// path. -->
<robot name="mesh_bot">
  <link name="body">
    <collision>
      <geometry><mesh filename="meshes/cube.stl" scale="0.2 0.2 0.2"/></geometry>
    </collision>
  </link>
  <link name="arm">
    <collision>
      <origin xyz="0 0 2.0"/>
      <geometry><mesh filename="package://pkg_a/meshes/cube.stl" scale="0.1 0.1 0.1"/></geometry>
    </collision>
  </link>
  <link name="tool"/>
  <joint name="turn" type="revolute">
    <parent link="body"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed"><parent link="arm"/><child link="tool"/><origin xyz="0.3 0 2.0"/></joint>
</robot>
