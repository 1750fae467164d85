"""The instruments of chapter 3 of the thesis, plus a DVL and a USBL fix.

Defaults are the datasheet/thesis values; where the thesis gives no number the default
is an assumption and says so. Degrees appear only in config keys ending ``_deg`` or
``_deg_s``; everything stored is SI.
"""

from __future__ import annotations

import math

import numpy as np

from kambara_env.sensors import _kernels as K
from kambara_env.sensors._reader import DEG, Reader
from kambara_env.sensors.base import Sensor

PSI_TO_PA = 6894.757293168
ANG3 = ("phi", "theta", "psi")


def _adc(r: Reader, bits: int, lo_v: float, hi_v: float):
    """A/D settings: bits, input range [V]."""
    bits = r.integer("adc_bits", bits, 4, 24)
    rng = r.ranges("adc_range_v", 1, [lo_v, hi_v])[0]
    return bits, float(rng[0]), float(rng[1])


def _analog_chain(comp, a, b, offset_v, volts_per_unit, out_lo_v, out_hi_v, bits, adc_lo,
                  adc_hi, phys_lo=-np.inf, phys_hi=np.inf):
    """Range and quantisation in SI of value -> volts = offset + k value -> A/D.

    The transducer output saturates at [out_lo_v, out_hi_v], the A/D at its input range
    (codes 0..2^bits-1); the A/D LSB becomes a quantisation step on the grid
    q0 + n q with q0 = (adc_lo - offset)/k. Identical to converting through volts.
    """
    lsb = (adc_hi - adc_lo) / 2**bits
    q = lsb / volts_per_unit
    q0 = (adc_lo - offset_v) / volts_per_unit
    lo = max(phys_lo, (max(out_lo_v, adc_lo) - offset_v) / volts_per_unit, q0)
    hi = min(phys_hi, (min(out_hi_v, adc_hi) - offset_v) / volts_per_unit,
             q0 + (2**bits - 1) * q)
    # snap the limits onto the code grid: saturated readings are the end codes
    lo = q0 + math.ceil((lo - q0) / q - 1e-9) * q
    hi = q0 + math.floor((hi - q0) / q + 1e-9) * q
    comp[K.C_LO, a:b], comp[K.C_HI, a:b] = lo, hi
    comp[K.C_Q, a:b], comp[K.C_Q0, a:b] = q, q0


class DepthSensor(Sensor):
    """Sensor Technics PTE2005G1A gauge pressure transmitter, 0-5 psi (section 3.3.1).

    depth z -> gauge pressure p = rho g z -> volts 1.03 V + 5 V p / 5 psi (about
    14.2 mV/cm in fresh water, the thesis measured ~14 mV/cm) -> A/D -> depth. Default
    A/D: 12 bits over 0-10 V (assumed; a 0-5 V input would clip the 1.03-6.03 V output
    at 2.8 m), LSB 2.44 mV = 1.7 mm, within the thesis' 0.5-1 cm sensitivity. Range
    0 (surface; a gauge sensor reads no negative depth) to 5 psi = 3.51 m fresh water.
    The port sits at ``position_m`` (body frame): it reads z + (R r)_z.
    """

    TYPE, CODE = "depth", K.T_DEPTH
    OUTPUT_NAMES = ("depth",)
    GROUPS = (("", "", 0, 1),)
    OBSERVES = ("z", "phi", "theta")
    DIGITAL = False
    DEFAULTS = {"rate_hz": 200.0, "noise_std": 0.002, "bias_walk": 1e-4}

    def _specific(self, r):
        self.water_density = r.number("water_density", 1000.0, positive=True)
        self.gravity = r.number("gravity", 9.81, positive=True)
        fs_psi = r.number("full_scale_psi", 5.0, positive=True)
        self.zero_offset_v = r.number("zero_offset_v", 1.03)
        self.span_v = r.number("span_v", 5.0, positive=True)
        self.adc = _adc(r, 12, 0.0, 10.0)
        self.sp[K.P_R:K.P_R + 3] = r.vector("position_m", 3, 0.0)
        self.full_scale_pa = fs_psi * PSI_TO_PA
        self.max_depth = self.full_scale_pa / (self.water_density * self.gravity)
        self.volts_per_m = self.span_v / self.max_depth
        v0 = self.zero_offset_v
        _analog_chain(self.comp, 0, 1, v0, self.volts_per_m, v0, v0 + self.span_v, *self.adc,
                      phys_lo=0.0, phys_hi=self.max_depth)

    def electrical_chain(self, depth: float) -> float:
        """The explicit chain depth -> pressure -> volts -> A/D code -> depth (no noise);
        the suite's kernel does the same in SI (``tests`` compare the two)."""
        p = min(max(self.water_density * self.gravity * depth, 0.0), self.full_scale_pa)
        v = self.zero_offset_v + self.span_v * p / self.full_scale_pa
        bits, lo, hi = self.adc
        code = min(max(math.floor((v - lo) / ((hi - lo) / 2**bits) + 0.5), 0), 2**bits - 1)
        vq = lo + code * (hi - lo) / 2**bits
        return (vq - self.zero_offset_v) / self.span_v * self.full_scale_pa / (
            self.water_density * self.gravity)



class Accelerometer(Sensor):
    """Summit Instruments 34103A tri-axial accelerometer, +-1.5 g (section 3.3.2).

    Reads the specific force f = R^T (a - g) + alpha x r + omega x (omega x r) in the
    body frame (x fwd, y starboard, z down) at the mount point r (``position_m``, body
    frame; section 2.2.4); g = (0, 0, +g) in the z-down ground frame, so at rest level
    the z axis reads -g (magnitude 1 g, "up" is positive specific force). Volts =
    2.5 V + f / g x 1.5 V/g, output swing 0.25 V .. Vs - 0.25 V (= +-1.5 g), then a 12
    bit A/D over 0-5 V (assumed; LSB 0.8 mg). Accelerations come from the dynamics'
    derivative; omega, alpha are the Euler rates (see ``_kernels``). Noise and drift are
    assumptions (1 mg white, 1e-3 m/s^2/sqrt(s) walk): the datasheet values are not in
    the thesis.
    """

    TYPE, CODE = "accelerometer", K.T_ACCEL
    OUTPUT_NAMES = ("f_x", "f_y", "f_z")
    GROUPS = (("", "", 0, 3),)
    OBSERVES = ("dx", "dy", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
    DIGITAL = False
    DEFAULTS = {"rate_hz": 100.0, "noise_std": 0.01, "bias_walk": 1e-3}

    def _specific(self, r):
        self.gravity = r.number("gravity", 9.81, positive=True)
        vs = r.number("supply_v", 5.0, positive=True)
        zero = r.number("zero_g_v", 2.5, positive=True)
        margin = r.number("swing_margin_v", 0.25, lo=0.0)
        self.range_g = r.number("range_g", 1.5, lo=1.0, hi=7.5)
        adc = _adc(r, 12, 0.0, 5.0)
        if not margin < zero < vs - margin:
            raise r.error("zero_g_v", zero, f"a bias inside the output swing "
                          f"[{margin}, {vs - margin}] V")
        self.volts_per_g = (vs - margin - zero) / self.range_g
        self.sp[K.P_R:K.P_R + 3] = r.vector("position_m", 3, 0.0)
        self.sp[K.P_G] = self.gravity
        _analog_chain(self.comp, 0, 3, zero, self.volts_per_g / self.gravity, margin,
                      vs - margin, *adc)


class TCM2(Sensor):
    """Precision Navigation TCM2 compass/inclinometer (section 3.3.4, 4.2.1).

    Roll and pitch are the Euler angles phi, theta (the thesis' test shows it measures
    the Euler roll); heading from the triaxial magnetometer, tilt-compensated with roll
    and pitch and corrected by the declination: with no hard iron it equals psi. The body
    field is b = R^T B_earth + b_hard + I c, I = amps_per_newton sum|T_i| (thruster current)
    and c = ``hard_iron_per_amp_ut``; if any axis exceeds +-80 uT the sample is invalid
    (magnetometer out-of-range error). Earth field default 58 uT, inclination -66 deg,
    declination 12 deg (Canberra, assumed). Resolution 0.2 deg, 20 Hz (1-30 Hz).
    Noise: yaw variance 0.0202 deg^2 at rest (thesis) is the total incl. the 0.2 deg
    quantisation (0.2^2/12), so white std = sqrt(0.0202 - 0.00333) = 0.130 deg; roll and
    pitch stayed constant but for occasional 0.2 deg steps, so 0.05 deg (assumed). Tilt
    range +-50 deg (TCM2-50, assumed).
    """

    TYPE, CODE = "tcm2", K.T_TCM2
    OUTPUT_NAMES = ANG3
    GROUPS = (("", "_deg", 0, 3),)
    ANGLES = (0, 1, 2)
    OBSERVES = ANG3
    RATE_RANGE = (1.0, 30.0)
    DEFAULTS = {"rate_hz": 20.0,
                "noise_std_deg": [0.05, 0.05, math.sqrt(0.0202 - 0.2**2 / 12)],
                "resolution_deg": 0.2,
                "range_deg": [[-50.0, 50.0], [-50.0, 50.0], [-180.0, 180.0]]}

    def _specific(self, r):
        f = r.number("earth_field_ut", 58.0, positive=True)
        inc = r.number("inclination_deg", -66.0, lo=-90.0, hi=90.0) * DEG
        dec = r.number("declination_deg", 12.0, lo=-180.0, hi=180.0) * DEG
        sp = self.sp
        sp[K.P_BEARTH:K.P_BEARTH + 3] = f * np.array(
            [math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)])
        sp[K.P_HARD:K.P_HARD + 3] = r.vector("hard_iron_ut", 3, 0.0)
        sp[K.P_PERAMP:K.P_PERAMP + 3] = r.vector("hard_iron_per_amp_ut", 3, [0.5, 0.5, 2.0])
        sp[K.P_AMPS] = r.number("amps_per_newton", 0.5, lo=0.0)
        sp[K.P_BLIMIT] = r.number("field_limit_ut", 80.0, positive=True)
        sp[K.P_DECL] = dec
        sp[K.P_HFIELD] = 1.0 if r.flag("heading_from_field", True) else 0.0

    def field_body(self, state, thrust) -> np.ndarray:
        """Modelled magnetometer field in the body frame [uT]."""
        from kambara_env.vehicle.dynamics import rotation_matrix

        s, u = np.asarray(state, float), np.asarray(thrust, float)
        sp = self.sp
        Rm = rotation_matrix(s[6], s[8], s[10])
        cur = sp[K.P_AMPS] * np.abs(u).sum()
        return (Rm.T @ sp[K.P_BEARTH:K.P_BEARTH + 3] + sp[K.P_HARD:K.P_HARD + 3]
                + cur * sp[K.P_PERAMP:K.P_PERAMP + 3])



class DGS3(Sensor):
    """KVH DGS3 gyro-stabilised compass (section 3.3.3): Euler angles, 20 Hz, 0.1 deg
    resolution, zero-point drift bounded to +-0.8 deg (Gauss-Markov, tau 1800 s,
    stationary std 0.3 deg, clipped; assumed shape). White noise from the thesis'
    variances roll 0.023, pitch 0.027, yaw 0.071 deg^2 minus the 0.1^2/12 quantisation.
    """

    TYPE, CODE = "dgs3", K.T_DGS3
    OUTPUT_NAMES = ANG3
    GROUPS = (("", "_deg", 0, 3),)
    ANGLES = (0, 1, 2)
    OBSERVES = ANG3
    DEFAULTS = {"rate_hz": 20.0,
                "noise_std_deg": [math.sqrt(v - 0.1**2 / 12) for v in (0.023, 0.027, 0.071)],
                "resolution_deg": 0.1, "bias_walk_deg": 0.01, "bias_tau_s": 1800.0,
                "bias_limit_deg": 0.8, "range_deg": [-180.0, 180.0]}



class MotionPak(Sensor):
    """Systron Donner MotionPak (section 3.3.5): rate gyros (omega = Euler rates) and
    servo accelerometers (specific force as :class:`Accelerometer`). Ranges: gyro
    50-500 deg/s (default 50), accel 1-10 g (default 2: the 1 g option pins on gravity).
    Bandwidth: a first-order low-pass at ``*_bandwidth_hz`` (gyro 60, accel 100)
    discretised at the sample rate. Full scale maps onto a 12 bit A/D (assumed). Noise
    and drift are assumptions (not in the thesis).
    """

    TYPE, CODE = "motionpak", K.T_MOTIONPAK
    OUTPUT_NAMES = ("p", "q", "r", "f_x", "f_y", "f_z")
    GROUPS = (("gyro_", "_deg_s", 0, 3), ("accel_", "", 3, 6))
    OBSERVES = ("dx", "dy", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
    DIGITAL = False
    DEFAULTS = {"rate_hz": 100.0, "gyro_noise_std_deg_s": 0.02, "gyro_bias_walk_deg_s": 0.002,
                "accel_noise_std": 0.005, "accel_bias_walk": 5e-4}

    def _specific(self, r):
        g = r.number("gravity", 9.81, positive=True)
        self.sp[K.P_G] = g
        self.sp[K.P_R:K.P_R + 3] = r.vector("position_m", 3, 0.0)
        gyro = r.number("gyro_range_deg_s", 50.0, lo=50.0, hi=500.0) * DEG
        acc = r.number("accel_range_g", 2.0, lo=1.0, hi=10.0) * g
        bits = r.integer("adc_bits", 12, 4, 24)
        for a, b, fs, bw_key, bw in ((0, 3, gyro, "gyro_bandwidth_hz", 60.0),
                                     (3, 6, acc, "accel_bandwidth_hz", 100.0)):
            # full scale +-fs on +-1 V (the volts cancel): A/D over the same span
            _analog_chain(self.comp, a, b, 0.0, 1.0 / fs, -1.0, 1.0, bits, -1.0, 1.0)
            f = r.number(bw_key, bw, positive=True)
            self.comp[K.C_LP, a:b] = 1.0 - math.exp(-2.0 * math.pi * f / self.rate_hz)


class DVL(Sensor):
    """Doppler velocity log (beyond the thesis): body-frame velocity of the transducer,
    R^T v + omega x r, 5 Hz, 5 mm/s noise, 1 mm/s resolution, +-5 m/s (assumed)."""

    TYPE, CODE = "dvl", K.T_DVL
    OUTPUT_NAMES = ("u", "v", "w")
    GROUPS = (("", "", 0, 3),)
    OBSERVES = ("dx", "dy", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
    DEFAULTS = {"rate_hz": 5.0, "noise_std": 0.005, "resolution": 0.001,
                "range": [-5.0, 5.0]}

    def _specific(self, r):
        self.sp[K.P_R:K.P_R + 3] = r.vector("position_m", 3, 0.0)


class USBL(Sensor):
    """Acoustic position fix (USBL-like, beyond the thesis): ground-frame position of the
    transponder at r, 1 Hz, 0.1 m noise, 0.5 s latency, 2 % outliers of +-2 m (assumed)."""

    TYPE, CODE = "usbl", K.T_USBL
    OUTPUT_NAMES = ("x", "y", "z")
    GROUPS = (("", "", 0, 3),)
    OBSERVES = ("x", "y", "z", "phi", "theta", "psi")
    DEFAULTS = {"rate_hz": 1.0, "latency_s": 0.5, "noise_std": 0.1, "resolution": 0.01,
                "spike_prob": 0.02, "spike_magnitude": 2.0, "range": [-1000.0, 1000.0]}

    def _specific(self, r):
        self.sp[K.P_R:K.P_R + 3] = r.vector("position_m", 3, 0.0)


SENSOR_TYPES = {cls.TYPE: cls for cls in (DepthSensor, Accelerometer, TCM2, DGS3, MotionPak,
                                          DVL, USBL)}
