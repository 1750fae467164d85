# The thesis' sensor suite (chapter 3): depth transmitter, Summit accelerometer, TCM2.
# Units: SI; angles only in keys ending _deg (rates _deg_s). Omitted keys take the
# datasheet defaults documented in kambara_env/sensors/instruments.py.
noise_scale: 1.0
sensors:
  depth:
    type: depth                # Sensor Technics PTE2005G1A, 0-5 psi, 1.03 V + 5 V span
    rate_hz: 200               # analog, 1 ms response: sampled at hundreds of Hz
    water_density: 1000.0      # fresh water (test tank); 1025 for sea water
    adc_bits: 12               # assumed A/D: 12 bits over 0-10 V (LSB 1.7 mm)
    adc_range_v: [0.0, 10.0]
    noise_std: 0.002           # m (assumed; thesis: sensitive to 0.5 cm)
    bias_walk: 1.0e-4          # m/sqrt(s)
  accelerometer:
    type: accelerometer        # Summit Instruments 34103A, +-1.5 g
    rate_hz: 100
    position_m: [0.20, 0.0, -0.10]   # assumed mount point (thesis gives none), body frame
    range_g: 1.5
    adc_bits: 12
    adc_range_v: [0.0, 5.0]
    noise_std: 0.01            # m/s^2 (about 1 mg, assumed)
    bias_walk: 1.0e-3          # m/s^2/sqrt(s)
  compass:
    type: tcm2                 # Precision Navigation TCM2
    rate_hz: 20
    resolution_deg: 0.2
    noise_std_deg: [0.05, 0.05, 0.1299]   # yaw: variance 0.0202 deg^2 incl. quantisation
    earth_field_ut: 58.0
    inclination_deg: -66.0
    declination_deg: 12.0
    hard_iron_per_amp_ut: [0.5, 0.5, 2.0]
    # The heading is hard-iron calibrated (the thesis' chapter 5 plans continuous
    # calibration); the raw field still drives the 80 uT out-of-range flag. Set true to
    # let thruster current bend the heading (a robustness study, not the default).
    heading_from_field: false
    amps_per_newton: 0.5
    field_limit_ut: 80.0
