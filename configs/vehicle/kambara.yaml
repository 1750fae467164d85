# Kambara as in the thesis (Appendix A geometry, Appendix C script constants). SI units.
# Thruster limits and time constants are not in the thesis: assumed values.
m_bottom: 50.0        # kg, bottom chamber
r_bottom: 0.135       # m
len_bottom: 0.7       # m
m_top: 25.0           # kg, top chamber
r_top: 0.135          # m
len_top: 0.55         # m
m_motor: 7.0          # kg, each of five motors
r_motor: 0.05         # m
len_motor: 0.4        # m
l1: 0.28              # m, roll arm of T3/T4
l2: 0.52              # m, yaw arm of T1/T2
l3: 0.22              # m, pitch arm of T3/T4
l4: 0.54              # m, pitch arm of T5
l5: 0.10              # m, pitch arm of T1/T2
l6: 0.15              # m, centre of buoyancy above centre of gravity
l7: 0.38
l8: 0.05
l9: 0.01
l10: -0.01
l11: 0.04
l12: -0.10
mu_x: 10.0            # N s/m
mu_y: 10.0
mu_z: 10.0
mu_phi: 10.0          # N m s/rad
mu_theta: 10.0
mu_psi: 10.0
g: 9.81               # m/s^2
thrust_forward_max: [20.0, 20.0, 20.0, 20.0, 20.0]   # N (assumed)
thrust_reverse_max: [15.0, 15.0, 15.0, 15.0, 15.0]   # N (assumed)
thruster_time_constant: [0.1, 0.1, 0.1, 0.1, 0.1]    # s (assumed)
thruster_deadband: [0.02, 0.02, 0.02, 0.02, 0.02]    # fraction of full command
