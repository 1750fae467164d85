# Hydrodynamic coefficients of Kambara for plant="hydrodynamic" (kambara_env/vehicle/hydro.py).
# Body axes x forward, y starboard, z down, origin at the thesis' centre of gravity; SI units.
# Fossen's sign convention made positive: added_mass = -diag(X_udot, Y_vdot, Z_wdot, K_pdot,
# M_qdot, N_rdot), damping = -diag(X_u, ...); order surge, sway, heave, roll, pitch, yaw.
# The rigid body (mass 110 kg, inertia about the CG, thruster arms, g) comes from the
# vehicle file (configs/vehicle/kambara.yaml) and is not repeated here.
#
# SOURCES. The thesis has no added mass and no quadratic damping: those are ASSUMPTIONS,
# the BlueROV2 Heavy identification of von Benzon et al. 2022 ("An open-source benchmark
# simulator: control of a BlueROV2 underwater robot", J. Mar. Sci. Eng. 10, 1898, Table A1;
# m = 13.5 kg) scaled to Kambara by geometric similarity with the same water density:
#   length scale k = (110 kg / 13.5 kg)^(1/3) = 2.0123 (equal mean density; both vehicles
#   are near neutrally buoyant). Check against the thesis geometry: Kambara's width across
#   T1/T2 is 2 l2 + 2 r_motor = 1.14 m, the BlueROV2 Heavy's about 0.575 m: ratio 1.98.
#   added mass (kg)            ~ rho L^3 -> x k^3 = 8.1481
#   added inertia (kg m^2)     ~ rho L^5 -> x k^5 = 32.994
#   quadratic force (N s^2/m^2) ~ rho L^2 (drag 0.5 rho Cd A u^2) -> x k^2 = 4.0492
#   quadratic moment (N m s^2) ~ rho L^5 (drag on an arm L at speed w L) -> x k^5
added_mass: [51.822, 58.015, 152.207, 6.236, 4.454, 7.325]
#   BlueROV2 Heavy: [6.36, 7.12, 18.68, 0.189, 0.135, 0.222] x [k^3, k^3, k^3, k^5, k^5, k^5]
linear_damping: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
#   thesis script (Appendix C): ux = uy = uz = uphi = utheta = upsi = 10 (N s/m, N m s),
#   the thesis plant's linear friction, kept so that the two plants share it.
quadratic_damping: [570.94, 878.68, 769.35, 39.26, 15.51, 49.49]
#   BlueROV2 Heavy: [141, 217, 190, 1.19, 0.47, 1.5] x [k^2, k^2, k^2, k^5, k^5, k^5]
r_g: [0.0, 0.0, 0.0]          # m, thesis: the body origin is the centre of gravity
r_b: [0.0, 0.0, -0.15]        # m, thesis l6 = 0.15 m: centre of buoyancy above the CG
buoyancy_ratio: 1.0           # B / W, thesis: neutrally buoyant
# Per-episode randomisation ranges (used by the env's randomize: {hydro: true}); the
# scaled coefficients are uncertain by at least this much (ASSUMPTION: +-30 % for the
# borrowed added mass and quadratic damping, +-20 % for the thesis' linear friction).
randomize:
  added_mass_scale: [0.7, 1.3]
  linear_damping_scale: [0.8, 1.2]
  quadratic_damping_scale: [0.7, 1.3]
