"""Reproductions of the thesis' MATLAB experiments (Appendix C).

``python -m kambara_env.thesis simulate`` runs the simulation of section 4.2.2.1;
``python -m kambara_env.thesis filter`` the Kalman filter tests of section 4.2.2.2.
"""
