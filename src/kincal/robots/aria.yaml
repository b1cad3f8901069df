# ARIA (Accrea), nominal Hayati/mDH parameters: paper Table 1 (theta = angular offset theta_i^0),
# joint limits of eq. 2. The printed lower bound of q3 ("2 pi <= q3 <= 1.69") is garbled; we use
# -pi, in agreement with the maker's URDF (accrea/aria-ros aria_v2.urdf: Joint_3 -3.143 .. 1.689).
# beta = 0 for every link (sec. 2.1). Base and tool are identity (the fixture setup, sec. 4.3).
# identify: the paper's 24 parameters, theta/d/a/alpha of each link with beta2 instead of d2
# (links 2 has parallel joint axes; Tables 3-4, sec. 5.2).
name: ARIA
convention: hayati
angle_unit: rad
length_unit: m
links:
  - {name: arm_joint_1, theta: 0.0, d: 0.205, a: 0.0, alpha: 1.5707963267948966, beta: 0.0, type: revolute, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: arm_joint_2, theta: 0.0, d: 0.0, a: 0.41, alpha: 0.0, beta: 0.0, type: revolute, limits: [-0.97, 3.615]}
  - {name: arm_joint_3, theta: 1.5707963267948966, d: -0.0048, a: 0.03, alpha: 1.5707963267948966, beta: 0.0, type: revolute, limits: [-3.141592653589793, 1.69]}
  - {name: arm_joint_4, theta: 0.0, d: 0.336, a: 0.0, alpha: -1.5707963267948966, beta: 0.0, type: revolute, limits: [-6.283185307179586, 6.283185307179586]}
  - {name: arm_joint_5, theta: 0.0, d: -0.049, a: 0.0, alpha: 1.5707963267948966, beta: 0.0, type: revolute, limits: [-3.141592653589793, 3.141592653589793]}
  - {name: arm_joint_6, theta: 0.0, d: 0.202, a: 0.0, alpha: 0.0, beta: 0.0, type: revolute, limits: [-6.283185307179586, 6.283185307179586]}
identify: [theta1, d1, a1, alpha1, theta2, a2, alpha2, beta2, theta3, d3, a3, alpha3,
           theta4, d4, a4, alpha4, theta5, d5, a5, alpha5, theta6, d6, a6, alpha6]
base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}
tool: {xyz: [0, 0, 0], rpy: [0, 0, 0]}
