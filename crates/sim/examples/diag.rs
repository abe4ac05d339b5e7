use avmfss_sim::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args[1].parse().unwrap();
    let p0: f64 = args[2].parse().unwrap();
    let v0: f64 = args[3].parse().unwrap();
    let seeds: u64 = args[4].parse().unwrap();
    let t: f64 = args[5].parse().unwrap();
    for seed in 0..seeds {
        let mut streams = JobStreams::from_seed(seed);
        let mesh = initial_mesh(n, p0, &mut streams).unwrap();
        let dynamics = Dynamics { v0, ..Dynamics::default() };
        let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
        let steps = (t / 0.01) as u64;
        let mut hist: std::collections::VecDeque<Mesh> = Default::default();
        for s in 0..steps {
            if s % 5 == 0 { hist.push_back(sim.mesh.clone()); if hist.len() > 20 { hist.pop_front(); } }
            if let Err(e) = sim.run_steps(1) {
                let c = match &e { SimError::Invariant { cell: Some(c), .. } => *c, _ => { println!("seed {seed}: {e}"); break } };
                println!("seed {seed} step {s}: {e}");
                let mut local = Vec::new();
                for (k, m) in hist.iter().enumerate() {
                    let (a, p, _) = m.cell_geometry(c, &mut local);
                    m.local_polygon(c, &mut local);
                    let ne = local.len();
                    let mut emin = f64::INFINITY; let mut emax: f64 = 0.0;
                    for i in 0..ne { let d = [local[(i+1)%ne][0] - local[i][0], local[(i+1)%ne][1] - local[i][1]]; let l = (d[0]*d[0]+d[1]*d[1]).sqrt(); emin = emin.min(l); emax = emax.max(l); }
                    println!("  -{:3} sides {ne} A {a:.4} (A0 {:.3}) P {p:.3} (P0 {:.3}) edge {emin:.4}..{emax:.3}", (hist.len()-k)*5, m.target_area[c], m.target_perimeter[c]);
                }
                break;
            }
        }
    }
}
