#ee tool
<robot name="x"><link name="a"><joint name="j" type="revolute"><parent link="a"/>