"""A planar n-link arm URDF (x-z plane, joints about -y, a fixed frame TIP at the end) for tests."""


def planar_urdf(lengths, masses=None, name="planar", radius=0.02, tip="TIP"):
    masses = masses or [0.5] * len(lengths)
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">\n  <link name="base"/>']
    parent = "base"
    x = 0.0
    for i, (l, m) in enumerate(zip(lengths, masses, strict=True), start=1):
        iyy = m * (3 * radius**2 + l * l) / 12
        out.append(f'''  <link name="link{i}">
    <inertial><origin xyz="{l/2} 0 0"/><mass value="{m}"/>
      <inertia ixx="{m*radius**2/2}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{iyy}"/></inertial>
    <visual><origin xyz="{l/2} 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="{radius}" length="{l}"/></geometry></visual>
  </link>
  <joint name="j{i}" type="revolute"><parent link="{parent}"/><child link="link{i}"/>
    <origin xyz="{x} 0 0"/><axis xyz="0 -1 0"/><limit lower="-3.14" upper="3.14" effort="50" velocity="10"/></joint>''')
        parent, x = f"link{i}", l
    out.append(f'''  <link name="{tip}"/>
  <joint name="tip_joint" type="fixed"><parent link="{parent}"/><child link="{tip}"/><origin xyz="{x} 0 0"/></joint>
</robot>''')
    return "\n".join(out)
