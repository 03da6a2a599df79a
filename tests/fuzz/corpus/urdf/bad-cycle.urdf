#ee b
<robot name="c"><link name="a"/><link name="b"/>
<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="a"/><axis xyz="0 0 0"/><limit lower="1" upper="-1" effort="1" velocity="nan"/></joint></robot>