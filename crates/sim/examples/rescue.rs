use avmfss_sim::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args[1].parse().unwrap();
    let p0: f64 = args[2].parse().unwrap();
    let v0: f64 = args[3].parse().unwrap();
    let dt: f64 = args[4].parse().unwrap();
    let seeds: u64 = args[5].parse().unwrap();
    for seed in 0..seeds {
        let mut streams = JobStreams::from_seed(seed);
        let mesh = initial_mesh(n, p0, &mut streams).unwrap();
        let dynamics = Dynamics { v0, dt, ..Dynamics::default() };
        let mut sim = Simulation::new(mesh, dynamics, streams.noise).unwrap();
        let mut t = 0.0;
        while t < 22.0 {
            let r = sim.advance(0.2);
            t += 0.2;
            if r.is_err() || sim.rescued_steps > 0 {
                println!("seed {seed}: t {t:.1} rescued {} max {} {:?}", sim.rescued_steps, sim.substeps_max, r.err().map(|e| e.to_string()));
                break;
            }
        }
    }
}
