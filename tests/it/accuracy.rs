//! What accuracy costs: the integrators' orders, and the study's table.

use avmfss::sim::{Dynamics, Integrator, Simulation, T1Rule};
use avmfss::study::accuracy::{accuracy_study, StudyConfig};

use crate::support::sim::simulation;

/// Positions after `time` from the same start, with no noise and no T1s.
fn positions_after(
    start: &Simulation,
    integrator: Integrator,
    dt: f64,
    time: f64,
) -> Vec<[f64; 2]> {
    let mut sim = start.clone();
    sim.set_dynamics(Dynamics {
        integrator,
        dt,
        ..sim.dynamics
    })
    .unwrap();
    sim.advance(time).unwrap();
    sim.mesh.positions.clone()
}

fn max_distance(start: &Simulation, a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            let d = start.mesh.torus.delta(*p, *q);
            d[0].hypot(d[1])
        })
        .fold(0.0, f64::max)
}

#[test]
fn heun_converges_as_dt_squared_and_euler_as_dt() {
    // A well relaxed solid (its shortest edge stays near 0.07: an edge close
    // to collapse makes the flow stiff, and both schemes first order), then
    // deterministic dynamics: propulsion with frozen polarities (D_r = 0),
    // no thermal noise, no T1s.
    let mut start = simulation(36, 3.75, 0.0, 17, 50.0);
    start
        .set_dynamics(Dynamics {
            v0: 0.2,
            rotational_diffusion: 0.0,
            temperature: 0.0,
            t1: T1Rule::with_threshold(0.0),
            ..Dynamics::default()
        })
        .unwrap();
    let time = 1.0;
    let reference = positions_after(&start, Integrator::Heun, 1.0 / 32768.0, time);
    let ladder = [0.01, 0.005, 0.0025, 0.00125];
    for (integrator, order) in [(Integrator::Euler, 1.0), (Integrator::Heun, 2.0)] {
        let errors: Vec<f64> = ladder
            .iter()
            .map(|&dt| {
                max_distance(
                    &start,
                    &positions_after(&start, integrator, dt, time),
                    &reference,
                )
            })
            .collect();
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            // Halving dt divides the error by 2^order (with 15% slack).
            assert!(
                ratio >= 0.85 * 2f64.powf(order),
                "{integrator:?}: errors {errors:?} fall by {ratio:.2} per halving, not {}",
                2f64.powf(order)
            );
        }
        assert!(
            errors[0] > 1e-9,
            "{integrator:?}: the test must move the vertices"
        );
    }
}

#[test]
fn the_study_fills_every_column_on_a_tiny_case() {
    let config = StudyConfig {
        n: 16,
        v0: 0.5,
        p0: 3.85,
        seeds: 4,
        t_run: 40.0,
        dts: vec![0.02, 0.01, 0.005],
    };
    let study = accuracy_study(&config);
    assert_eq!(study.accuracy.len(), 6, "two integrators, three steps");
    let csv = avmfss::report::to_csv(&study.accuracy).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for line in lines {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), header.len());
        for (name, cell) in header.iter().zip(&cells) {
            assert!(!cell.is_empty(), "{name} empty in {line}");
            if let Ok(x) = cell.parse::<f64>() {
                assert!(x.is_finite(), "{name} = {x} in {line}");
            }
        }
    }
    let reference = study
        .accuracy
        .iter()
        .find(|r| r.integrator == "heun" && r.dt == 0.005)
        .unwrap();
    assert_eq!(reference.tau_diff, 0.0, "the reference against itself");
    assert!(study
        .accuracy
        .iter()
        .all(|r| r.stable && r.seconds_per_time_unit > 0.0));
    assert_eq!(study.seeds.len(), 2, "2 and 4 seeds");
    assert!(study
        .seeds
        .iter()
        .all(|s| s.tau_err.is_finite() && s.core_hours_tau_1pct.is_finite()));
}
