//! Valve dynamics (docs/design.md section 3; Mynard et al. 2012 state, Garcia et al. 2005 energy-loss area),
//! parameters of the paper's tab:CircWholeHeartParameter.
//!
//!   s = (M_max - M_min) zeta + M_min,   A_eff = A_ref s / (1 - s)
//!   L = 2 pi rho / sqrt(A_eff),         B = rho / (2 A_eff^2)          (SI, converted to mmHg, mL, s)
//!   L dQ/dt = dp - R Q - B Q |Q| - c (dL/dt) Q
//!   dzeta/dt = (1 - zeta) K_o dp  if dp > 0,   zeta K_c dp  otherwise
//!
//! c is the circulation parameter `valve_inertance_form` (issue 15). c = 0 is the paper's (Mynard et
//! al. 2012) L(zeta) dQ/dt: with K = (1/2) L Q^2 it gives dK/dt = Q dp - R Q^2 - B |Q|^3 + (1/2) L' Q^2,
//! so a closing valve (L' > 0) adds kinetic energy to the blood column. c = 1/2 conserves it
//! (dK/dt = Q dp - R Q^2 - B |Q|^3). c = 1 is the momentum form d(L Q)/dt = dp - R Q - B Q |Q|
//! (dK/dt gets -(1/2) L' Q^2: the column's momentum is lost at the closing leaflets). With
//! L = 2 pi rho / sqrt(A_eff) and A_eff = A_ref s / (1 - s): dL/dt / L = -(M_max - M_min) dzeta/dt /
//! (2 s (1 - s)).
//!
//! No guard on small areas is needed: the flow equation is integrated implicitly.

use fmi2::units::PA_PER_MMHG;

/// Parameters of one valve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValveParams {
    /// Reference area, cm^2.
    pub a_ref: f64,
    pub m_max: f64,
    pub m_min: f64,
    /// Opening rate coefficient, 1/(mmHg s).
    pub k_o: f64,
    /// Closing rate coefficient, 1/(mmHg s).
    pub k_c: f64,
}

/// Inertance and Bernoulli coefficient at one valve state, in mmHg s^2/mL and mmHg s^2/mL^2.
#[derive(Clone, Copy, Debug)]
pub struct ValveCoefficients {
    pub l: f64,
    pub b: f64,
}

impl ValveParams {
    /// Effective area in m^2 at state zeta (zeta is clamped to [0, 1]: Radau keeps zeta in [0, 1] up to
    /// round-off, and the clamp only keeps such round-off from producing a negative area).
    pub fn area_m2(&self, zeta: f64) -> f64 {
        let z = zeta.clamp(0.0, 1.0);
        let s = (self.m_max - self.m_min) * z + self.m_min;
        self.a_ref * 1e-4 * s / (1.0 - s)
    }

    pub fn coefficients(&self, zeta: f64, rho: f64) -> ValveCoefficients {
        let a = self.area_m2(zeta);
        let l_si = 2.0 * std::f64::consts::PI * rho / a.sqrt(); // Pa s^2 / m^3
        let b_si = rho / (2.0 * a * a); // Pa s^2 / m^6
        ValveCoefficients {
            l: l_si * 1e-6 / PA_PER_MMHG,
            b: b_si * 1e-12 / PA_PER_MMHG,
        }
    }

    /// d zeta / dt for the pressure difference dp (mmHg) across the valve.
    pub fn zeta_rate(&self, zeta: f64, dp: f64) -> f64 {
        if dp > 0.0 {
            (1.0 - zeta) * self.k_o * dp
        } else {
            zeta * self.k_c * dp
        }
    }

    /// dQ/dt (mL/s^2) for a series resistance r (mmHg s/mL): (dp - r q - B q |q|) / L.
    ///
    /// This is the integrator's inner loop, so it is written with one division and one square root:
    /// with A_eff = n / d (n = A_ref s, d = 1 - s) and w = 1 / (n d), A_eff = n^2 w and
    /// 1 / A_eff = d^2 w; 1/L = sqrt(A_eff) / (2 pi rho) and B / L = (rho / 2) / A_eff^2 / L.
    /// `coefficients` is the readable form; a test checks that both agree.
    #[inline]
    pub fn flow_rate(&self, q: f64, zeta: f64, dp: f64, r: f64, rho: f64) -> f64 {
        // SI to mmHg, mL: L [mmHg s^2/mL] = L_si 1e-6 / PA, B [mmHg s^2/mL^2] = B_si 1e-12 / PA.
        const PA: f64 = PA_PER_MMHG;
        let z = zeta.clamp(0.0, 1.0);
        let s = (self.m_max - self.m_min) * z + self.m_min;
        let (n, d) = (self.a_ref * 1e-4 * s, 1.0 - s);
        let w = 1.0 / (n * d);
        let (area, inv_area) = (n * n * w, d * d * w);
        let inv_l = area.sqrt() * (PA * 1e6 / (2.0 * std::f64::consts::PI * rho));
        let b_over_l = (0.5 * rho * 1e-12 / PA) * inv_area * inv_area * inv_l;
        (dp - r * q) * inv_l - b_over_l * q * q.abs()
    }

    /// (dL/dt) / L (1/s) when zeta moves at `zeta_rate`: -(M_max - M_min) zeta' / (2 s (1 - s)).
    #[inline]
    pub fn inertance_log_rate(&self, zeta: f64, zeta_rate: f64) -> f64 {
        let z = zeta.clamp(0.0, 1.0);
        let dm = self.m_max - self.m_min;
        let s = dm * z + self.m_min;
        -0.5 * dm * zeta_rate / (s * (1.0 - s))
    }

    /// The right-hand side of the block (dQ/dt, dzeta/dt) with the inertance-rate term of form c
    /// (module comment): c = 0 gives exactly `flow_rate` (the paper's equation, bitwise).
    #[inline]
    pub fn rates(&self, q: f64, zeta: f64, dp: f64, r: f64, rho: f64, c: f64) -> [f64; 2] {
        let dz = self.zeta_rate(zeta, dp);
        let mut dq = self.flow_rate(q, zeta, dp, r, rho);
        if c != 0.0 {
            dq -= c * self.inertance_log_rate(zeta, dz) * q;
        }
        [dq, dz]
    }

    pub fn validate(&self, name: &str) -> Result<(), String> {
        if !(self.m_min > 0.0 && self.m_min < self.m_max && self.m_max < 1.0) {
            return Err(format!(
                "{name}: need 0 < {name}_M_min < {name}_M_max < 1, got M_min = {}, M_max = {}",
                self.m_min, self.m_max
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mitral() -> ValveParams {
        ValveParams {
            a_ref: 15.0,
            m_max: 0.7,
            m_min: 0.001,
            k_o: 15.0,
            k_c: 3.0,
        }
    }

    /// Hand calculation for the open mitral valve: A = 15 cm^2 * 0.7/0.3 = 35 cm^2.
    #[test]
    fn open_mitral_coefficients_by_hand() {
        let v = mitral();
        assert!((v.area_m2(1.0) - 35e-4).abs() < 1e-15);
        let c = v.coefficients(1.0, 1060.0);
        let b = 1060.0 / (2.0 * 35e-4f64.powi(2)) * 1e-12 / PA_PER_MMHG;
        let l = 2.0 * std::f64::consts::PI * 1060.0 / 35e-4f64.sqrt() * 1e-6 / PA_PER_MMHG;
        assert!((c.b / b - 1.0).abs() < 1e-14 && (c.l / l - 1.0).abs() < 1e-14);
        // A 4 mmHg gradient drives about sqrt(4 / B) = 3.5 L/s through the Bernoulli term alone.
        assert!(((4.0 / c.b).sqrt() - 3.5e3).abs() < 0.05e3);
    }

    /// B scales with A_eff^-2: closed/open = ((M_max/(1-M_max)) / (M_min/(1-M_min)))^2, about 5e6 for
    /// the mitral and 4e8 for the aortic valve (M_max = 0.95): the stiffness the integrator must take.
    #[test]
    fn closed_valve_stiffness_ratio() {
        let v = mitral();
        let ratio = v.coefficients(0.0, 1060.0).b / v.coefficients(1.0, 1060.0).b;
        let expect = ((0.7f64 / 0.3) / (0.001 / 0.999)).powi(2);
        assert!((ratio / expect - 1.0).abs() < 1e-12, "{ratio} vs {expect}");
        let aortic = ValveParams {
            a_ref: 7.0,
            m_max: 0.95,
            m_min: 0.001,
            k_o: 10.0,
            k_c: 6.0,
        };
        let r = aortic.coefficients(0.0, 1060.0).b / aortic.coefficients(1.0, 1060.0).b;
        assert!(r > 1e8, "{r}");
    }

    /// The fast form of flow_rate equals (dp - r q - B q|q|) / L from `coefficients`.
    #[test]
    fn flow_rate_matches_coefficients() {
        let v = mitral();
        for &(q, zeta, dp, r) in &[
            (100.0, 1.0, 4.0, 0.0),
            (-3.0, 0.0, -50.0, 0.01),
            (250.0, 0.37, 1.5, 0.05),
            (0.0, 1e-9, 0.0, 0.0),
        ] {
            let c = v.coefficients(zeta, 1060.0);
            let slow = (dp - r * q - c.b * q * q.abs()) / c.l;
            let fast = v.flow_rate(q, zeta, dp, r, 1060.0);
            assert!(
                (fast - slow).abs() <= 1e-12 * slow.abs().max(1e-300),
                "{fast} vs {slow}"
            );
        }
    }

    /// d ln L / d zeta of `inertance_log_rate` against central differences of ln L from `coefficients`.
    #[test]
    fn inertance_log_rate_matches_finite_differences() {
        let v = mitral();
        for &z in &[0.02, 0.3, 0.7, 0.98] {
            let d = 1e-6;
            let ln_l = |z: f64| v.coefficients(z, 1060.0).l.ln();
            let fd = (ln_l(z + d) - ln_l(z - d)) / (2.0 * d);
            let exact = v.inertance_log_rate(z, 1.0);
            assert!((exact / fd - 1.0).abs() < 1e-7, "zeta {z}: {exact} vs {fd}");
        }
    }

    /// Energy and momentum balances of a closing mitral valve (issue 15), integrated independently of
    /// the circulation's Radau by classical RK4 from an open valve carrying 300 mL/s against a held
    /// reverse gradient of 10 mmHg for 0.15 s (zeta 1 -> 0.01, the flow reverses), with
    /// W = int (Q dp - B |Q|^3) dt and M = int (dp - B Q |Q|) dt carried along, and the kinetic energy
    /// K = (1/2) L Q^2, L from `coefficients`:
    /// c = 1/2: K(T) - K(0) = W; c = 1: L Q (T) - L Q (0) = M; c = 0 (the paper's): K(T) - K(0) - W =
    /// int (1/2) L' Q^2 dt > 0 (the closing valve adds energy), and c = 1 loses that much instead.
    #[test]
    fn closing_valve_energy_and_momentum_balances() {
        let v = mitral();
        let (rho, dp) = (1060.0, -10.0);
        let run = |c: f64| {
            let f = |y: [f64; 4]| {
                let [dq, dz] = v.rates(y[0], y[1], dp, 0.0, rho, c);
                let b = v.coefficients(y[1], rho).b;
                [
                    dq,
                    dz,
                    y[0] * dp - b * y[0].abs().powi(3),
                    dp - b * y[0] * y[0].abs(),
                ]
            };
            let mut y = [300.0, 1.0, 0.0, 0.0];
            let h = 1e-5;
            for _ in 0..15_000 {
                let k1 = f(y);
                let k2 = f(std::array::from_fn(|i| y[i] + 0.5 * h * k1[i]));
                let k3 = f(std::array::from_fn(|i| y[i] + 0.5 * h * k2[i]));
                let k4 = f(std::array::from_fn(|i| y[i] + h * k3[i]));
                y = std::array::from_fn(|i| {
                    y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
                });
            }
            y
        };
        let l0 = v.coefficients(1.0, rho).l;
        let k0 = 0.5 * l0 * 300.0f64.powi(2);
        let kin = |y: [f64; 4]| 0.5 * v.coefficients(y[1], rho).l * y[0] * y[0];
        let half = run(0.5);
        assert!(
            half[1] < 0.02 && half[0] < 0.0,
            "closed and reversed: {half:?}"
        );
        assert!(
            ((kin(half) - k0) - half[2]).abs() < 1e-6 * k0,
            "c = 1/2: dK {} vs W {}",
            kin(half) - k0,
            half[2]
        );
        let mom = run(1.0);
        let lq = v.coefficients(mom[1], rho).l * mom[0] - l0 * 300.0;
        assert!(
            (lq - mom[3]).abs() < 1e-6 * l0 * 300.0,
            "c = 1: d(LQ) {lq} vs M {}",
            mom[3]
        );
        let paper = run(0.0);
        let gain = kin(paper) - k0 - paper[2];
        let loss = kin(mom) - k0 - mom[2];
        eprintln!("K0 {k0:.1} mmHg mL; int (1/2) L' Q^2: paper +{gain:.2}, momentum {loss:.2}");
        assert!(
            gain > 1e-3 * k0 && loss < -1e-3 * k0,
            "paper gains {gain}, momentum loses {loss} (K0 {k0})"
        );
    }

    #[test]
    fn zeta_rate_opens_and_closes() {
        let v = mitral();
        assert_eq!(v.zeta_rate(0.0, 2.0), 30.0);
        assert_eq!(v.zeta_rate(1.0, 2.0), 0.0);
        assert_eq!(v.zeta_rate(1.0, -2.0), -6.0);
        assert_eq!(v.zeta_rate(0.0, -2.0), 0.0);
    }
}
