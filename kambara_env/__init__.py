"""kambara_env: the AUV Kambara as a Gymnasium environment (see README.md)."""

from kambara_env.params import VehicleParams

__all__ = ["VehicleParams"]
