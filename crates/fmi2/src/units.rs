//! Unit definitions written into `<UnitDefinitions>` (FMI 2.0 section 2.2.2).
//!
//! Each unit is expressed in SI base units: value_SI = factor * value + offset.
//! The FMI interface uses the paper's clinical units (mmHg, mL, s); the 3D solver is SI inside.

/// A unit: name, SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) and factor.
#[derive(Clone, Copy, Debug)]
pub struct Unit {
    pub name: &'static str,
    pub kg: i32,
    pub m: i32,
    pub s: i32,
    pub a: i32,
    pub factor: f64,
}

/// mmHg in Pa (the conventional 13.5951 g/cm^3 x 9.80665 m/s^2 x 1 mm): the one definition of the
/// workspace; [`PA_PER_MMHG`] is its public name.
const MMHG: f64 = 133.322_387_415;

/// Every unit an FMU of this project may declare.
pub const UNITS: &[Unit] = &[
    Unit {
        name: "1",
        kg: 0,
        m: 0,
        s: 0,
        a: 0,
        factor: 1.0,
    },
    Unit {
        name: "s",
        kg: 0,
        m: 0,
        s: 1,
        a: 0,
        factor: 1.0,
    },
    Unit {
        name: "ms",
        kg: 0,
        m: 0,
        s: 1,
        a: 0,
        factor: 1e-3,
    },
    Unit {
        name: "1/s",
        kg: 0,
        m: 0,
        s: -1,
        a: 0,
        factor: 1.0,
    },
    Unit {
        name: "mmHg",
        kg: 1,
        m: -1,
        s: -2,
        a: 0,
        factor: MMHG,
    },
    Unit {
        name: "kPa",
        kg: 1,
        m: -1,
        s: -2,
        a: 0,
        factor: 1e3,
    },
    Unit {
        name: "Pa",
        kg: 1,
        m: -1,
        s: -2,
        a: 0,
        factor: 1.0,
    },
    Unit {
        name: "mL",
        kg: 0,
        m: 3,
        s: 0,
        a: 0,
        factor: 1e-6,
    },
    Unit {
        name: "mL/s",
        kg: 0,
        m: 3,
        s: -1,
        a: 0,
        factor: 1e-6,
    },
    Unit {
        name: "mL/mmHg",
        kg: -1,
        m: 4,
        s: 2,
        a: 0,
        factor: 1e-6 / MMHG,
    },
    Unit {
        name: "mmHg/mL",
        kg: 1,
        m: -4,
        s: -2,
        a: 0,
        factor: MMHG / 1e-6,
    },
    Unit {
        name: "mmHg.s/mL",
        kg: 1,
        m: -4,
        s: -1,
        a: 0,
        factor: MMHG / 1e-6,
    },
    Unit {
        name: "1/(mmHg.s)",
        kg: -1,
        m: 1,
        s: 1,
        a: 0,
        factor: 1.0 / MMHG,
    },
    Unit {
        name: "kg/m3",
        kg: 1,
        m: -3,
        s: 0,
        a: 0,
        factor: 1.0,
    },
    Unit {
        name: "cm2",
        kg: 0,
        m: 2,
        s: 0,
        a: 0,
        factor: 1e-4,
    },
    Unit {
        name: "mm",
        kg: 0,
        m: 1,
        s: 0,
        a: 0,
        factor: 1e-3,
    },
    Unit {
        name: "m",
        kg: 0,
        m: 1,
        s: 0,
        a: 0,
        factor: 1.0,
    },
];

pub fn lookup(name: &str) -> Option<&'static Unit> {
    UNITS.iter().find(|u| u.name == name)
}

/// mmHg in Pa.
pub const PA_PER_MMHG: f64 = MMHG;
/// mL per m^3 (volumes: mL at the FMI interface, m^3 inside the 3D solver).
pub const ML_PER_M3: f64 = 1e6;
