//! The rig's sensors as physics: quadrature encoders and the strain-gauge force bridges.
//!
//! The bridges produce what the thesis's calibration reads back: the inverse of eqs. B.4 and
//! B.6, with the sensor-frame F¹_x loading the Z bridge (7.3), plus Gaussian noise, then the
//! 12-bit ADC's quantisation and clipping.

use knee_hal::{IoConfig, GRAM_WEIGHT_N};
use nalgebra::{Matrix2, Vector2, Vector3};

/// Encoder counts of a joint position: the count of whole lines passed (floor).
pub fn encoder_counts(io: &IoConfig, q: &Vector3<f64>) -> [i64; 3] {
    core::array::from_fn(|j| (q[j] * io.encoder_counts_per_unit[j]).floor() as i64)
}

/// ADC codes [V_x, V_y, V_z] of the bridges for a base-frame force `f_n` (newtons) at the
/// cutter, with arm angle `theta12` = θ1 + θ2 (the sensor frame turns with link 2, eq. 7.1),
/// and bridge noise `noise_gw` (gram-weight, already drawn).
pub fn force_adc_codes(io: &IoConfig, theta12: f64, f_n: &Vector3<f64>, noise_gw: &Vector3<f64>) -> [i32; 3] {
    let cal = &io.force;
    // Base frame → sensor frame: the transpose of the rotation of eq. 7.1.
    let (s, c) = theta12.sin_cos();
    let f1 = Vector2::new(c * f_n[0] + s * f_n[1], -s * f_n[0] + c * f_n[1]) / GRAM_WEIGHT_N + Vector2::new(noise_gw[0], noise_gw[1]);
    let fz = f_n[2] / GRAM_WEIGHT_N + noise_gw[2];
    // B.1 inverted (B.2): V = K⁻¹ (F¹ − v).
    let k = Matrix2::new(cal.k_xy_gw_per_code[0][0], cal.k_xy_gw_per_code[0][1], cal.k_xy_gw_per_code[1][0], cal.k_xy_gw_per_code[1][1]);
    let v_xy = k.try_inverse().expect("validated: K is regular") * (f1 - Vector2::new(cal.offset_xy_gw[0], cal.offset_xy_gw[1]));
    // 7.3: F_z + (L2/L1) F¹_x = K_z V_z + v_z.
    let v_z = (fz + cal.z_coupling * f1[0] - cal.offset_z_gw) / cal.k_z_gw_per_code;
    let quantise = |v: f64| (v.round() as i64).clamp(io.adc_min_code() as i64, io.adc_max_code() as i64) as i32;
    [quantise(v_xy[0]), quantise(v_xy[1]), quantise(v_z)]
}
