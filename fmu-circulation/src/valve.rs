//! Valve dynamics (docs/design.md section 3; Mynard et al. 2012 state, Garcia et al. 2005 energy-loss area),
//! parameters of the paper's tab:CircWholeHeartParameter.
//!
//!   s = (M_max - M_min) zeta + M_min,   A_eff = A_ref s / (1 - s)
//!   L = 2 pi rho / sqrt(A_eff),         B = rho / (2 A_eff^2)          (SI, converted to mmHg, mL, s)
//!   L dQ/dt = dp - R Q - B Q |Q|
//!   dzeta/dt = (1 - zeta) K_o dp  if dp > 0,   zeta K_c dp  otherwise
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

    #[test]
    fn zeta_rate_opens_and_closes() {
        let v = mitral();
        assert_eq!(v.zeta_rate(0.0, 2.0), 30.0);
        assert_eq!(v.zeta_rate(1.0, 2.0), 0.0);
        assert_eq!(v.zeta_rate(1.0, -2.0), -6.0);
        assert_eq!(v.zeta_rate(0.0, -2.0), 0.0);
    }
}
