//! The published leaderboard entries (simulation boards, acrobot and pendubot), printed beside
//! our results. Values as the boards show them (DFKI `real_ai_gym_leaderboard`, commit
//! 81ea5bc); categories in percent.

use super::plant::System;

/// One performance-board entry: name and score v2.
pub struct PerformanceEntry {
    pub name: &'static str,
    pub score: f64,
}

/// One robustness-board entry: name, score v2 and the six categories (percent; `None` where
/// the board gives only the score).
pub struct RobustnessEntry {
    pub name: &'static str,
    pub score: f64,
    pub categories: Option<[f64; 6]>,
}

/// One ICRA 2025 global-policy entry: score, uptime (s), number of swing-ups.
pub struct GlobalEntry {
    pub name: &'static str,
    pub score: f64,
    pub uptime_s: f64,
    pub swingups: usize,
}

pub fn performance(system: System) -> Vec<PerformanceEntry> {
    let e = |name, score| PerformanceEntry { name, score };
    match system {
        System::Acrobot => vec![
            e("History SAC", 0.655),
            e("AR-EAPO", 0.633),
            e("evolsac", 0.524),
            e("TVLQR (iLQR traj.)", 0.504),
            e("iLQR Riccati", 0.396),
            e("iLQR-MPC", 0.345),
            e("MC-PILCO", 0.316),
        ],
        System::Pendubot => vec![
            e("History SAC", 0.682),
            e("AR-EAPO", 0.659),
            e("evolsac", 0.596),
            e("iLQR Riccati", 0.536),
            e("TVLQR", 0.526),
        ],
    }
}

pub fn robustness(system: System) -> Vec<RobustnessEntry> {
    let e = |name, score, categories| RobustnessEntry {
        name,
        score,
        categories,
    };
    match system {
        System::Acrobot => vec![
            e(
                "History SAC",
                0.751,
                Some([58.1, 23.8, 100.0, 100.0, 90.5, 78.0]),
            ),
            e(
                "AR-EAPO",
                0.727,
                Some([67.6, 28.6, 100.0, 100.0, 76.2, 64.0]),
            ),
            e(
                "evolsac",
                0.687,
                Some([64.8, 23.8, 100.0, 100.0, 47.6, 76.0]),
            ),
            e(
                "TVLQR (iLQR traj.)",
                0.607,
                Some([48.1, 19.0, 100.0, 95.2, 23.8, 78.0]),
            ),
            e("iLQR-MPC", 0.343, None),
            e("MC-PILCO", 0.241, None),
            e("iLQR Riccati", 0.138, None),
        ],
        System::Pendubot => vec![
            e(
                "AR-EAPO",
                0.913,
                Some([87.6, 81.0, 100.0, 100.0, 81.0, 98.0]),
            ),
            e(
                "evolsac",
                0.786,
                Some([75.2, 57.1, 100.0, 100.0, 71.4, 68.0]),
            ),
            e(
                "History SAC",
                0.770,
                Some([68.1, 47.6, 100.0, 100.0, 100.0, 46.0]),
            ),
            e("TVLQR", 0.767, Some([62.9, 90.5, 100.0, 100.0, 42.9, 64.0])),
            e("iLQR Riccati", 0.255, None),
        ],
    }
}

pub fn global(system: System) -> Vec<GlobalEntry> {
    let e = |name, score, uptime_s, swingups| GlobalEntry {
        name,
        score,
        uptime_s,
        swingups,
    };
    match system {
        System::Acrobot => vec![
            e("AR-EAPO", 0.658, 39.484, 21),
            e("VIMPPI", 0.648, 38.882, 16),
            e("Acados MPC", 0.630, 37.798, 21),
            e("MC-PILCO", 0.307, 18.408, 34),
            e("prx_analytical", 0.117, 7.002, 14),
        ],
        System::Pendubot => vec![
            e("VIMPPI", 0.799, 47.926, 16),
            e("AR-EAPO", 0.759, 45.538, 16),
            e("Acados MPC", 0.726, 43.554, 16),
            e("MC-PILCO", 0.509, 30.55, 23),
            e("prx_analytical", 0.240, 14.396, 13),
        ],
    }
}
