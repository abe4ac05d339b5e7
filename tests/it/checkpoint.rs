//! Checkpoints: a job paused and continued, or a shorter run continued to a
//! longer one, gives the uninterrupted run's result bit for bit.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use avmfss::job::checkpoint::Checkpoint;
use avmfss::job::{run_job, run_job_with, Control, Finished, JobResult, JobSpec};
use avmfss::sim::Integrator;

use crate::support::{scratch_dir, strip_wall};

/// Every effect on: propulsion with rotational diffusion, thermal noise,
/// line tension, T1s; every observable and a snapshot.
fn spec(integrator: Integrator, t_run: f64) -> JobSpec {
    let mut s = JobSpec::new(36, 0.7, 3.85, 11);
    s.model.temperature = 0.01;
    s.model.line_tension = 0.05;
    s.run.integrator = integrator;
    s.run.t_equil = 3.0;
    s.run.t_run = t_run;
    s.observe.t_lag_max = Some(8.0);
    s.observe.origin_interval = 1.0;
    s.observe.snapshot = true;
    s.observe.snapshot_lag = Some(4.0);
    s
}

fn run(spec: &JobSpec, resume: Option<Checkpoint>, keep_final: bool) -> Finished {
    let no = AtomicBool::new(false);
    run_job_with(
        spec,
        Control {
            stop: &no,
            pause: &no,
            save_now: &no,
            save: None,
            resume,
            keep_final,
        },
    )
    .unwrap()
}

fn done(f: Finished) -> (JobResult, Option<Box<Checkpoint>>) {
    match f {
        Finished::Done(r, kept) => (*r, kept.map(|k| k.last)),
        Finished::Paused(_) => panic!("paused unasked"),
    }
}

#[test]
fn a_short_run_continued_from_its_checkpoint_is_the_long_run_bit_for_bit() {
    let dir = scratch_dir("checkpoint");
    for integrator in [Integrator::Euler, Integrator::Heun] {
        let short = spec(integrator, 12.0);
        let (_, last) = done(run(&short, None, true));
        let last = last.expect("asked for");
        // Through a file, as the service keeps them.
        let path = dir.join(Checkpoint::file_name("job", 12.0));
        last.write(&path).unwrap();
        let read = Checkpoint::read(&path).unwrap();
        let mut long = spec(integrator, 24.0);
        // Threads change no bit: a checkpoint of one continues on two.
        long.run.threads = if integrator == Integrator::Heun { 2 } else { 1 };
        let (continued, _) = done(run(&long, Some(read), false));
        let fresh = run_job(&long).unwrap();
        assert_eq!(strip_wall(continued), strip_wall(fresh), "{integrator:?}");
    }
}

#[test]
fn pauses_anywhere_change_nothing() {
    let s = spec(Integrator::Heun, 30.0);
    let fresh = run_job(&s).unwrap();
    let pause = Arc::new(AtomicBool::new(false));
    let stop = AtomicBool::new(false);
    let mut resume = None;
    let mut pauses = 0;
    let result = loop {
        // Pause a few milliseconds in, wherever the run then is.
        let flag = pause.clone();
        let timer = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(3));
            flag.store(true, Ordering::SeqCst);
        });
        let outcome = run_job_with(
            &s,
            Control {
                stop: &stop,
                pause: &pause,
                save_now: &stop,
                save: None,
                resume: resume.take(),
                keep_final: false,
            },
        )
        .unwrap();
        timer.join().unwrap();
        pause.store(false, Ordering::SeqCst);
        match outcome {
            Finished::Done(r, _) => break *r,
            Finished::Paused(c) => {
                pauses += 1;
                // Round trip through JSON, as on disk.
                let text = serde_json::to_string(&*c).unwrap();
                resume = Some(serde_json::from_str(&text).unwrap());
            }
        }
    };
    assert!(pauses >= 1, "the run was never paused");
    assert_eq!(strip_wall(result), strip_wall(fresh));
}

#[test]
fn a_damaged_or_foreign_checkpoint_is_refused() {
    let dir = scratch_dir("checkpoint-bad");
    let s = spec(Integrator::Euler, 10.0);
    let (_, last) = done(run(&s, None, true));
    let last = last.unwrap();
    let path = dir.join("c.ckpt");
    last.write(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() - 10;
    bytes[at] = if bytes[at] == b'1' { b'2' } else { b'1' };
    std::fs::write(&path, &bytes).unwrap();
    let e = Checkpoint::read(&path).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // Another seed, or a shorter run: not a continuation.
    let mut other = s.clone();
    other.seed = 12;
    assert_eq!(last.continues(&other).unwrap_err().field, "checkpoint");
    let mut shorter = s.clone();
    shorter.run.t_run = 3.0;
    assert_eq!(last.continues(&shorter).unwrap_err().field, "t_run");
    // The default t_lag_max follows t_run: extending needs it given.
    let mut defaulted = s.clone();
    defaulted.observe.t_lag_max = None;
    let (_, c) = done(run(&defaulted, None, true));
    let mut longer = defaulted.clone();
    longer.run.t_run = 12.0;
    assert_eq!(
        c.unwrap().continues(&longer).unwrap_err().field,
        "checkpoint"
    );
}

#[test]
fn a_checkpoint_whose_state_is_broken_is_an_error_not_a_panic() {
    let s = spec(Integrator::Euler, 10.0);
    let (_, last) = done(run(&s, None, true));
    let good = last.unwrap().sim;
    let resume = |state| avmfss::sim::Simulation::resume(state, s.dynamics());
    assert!(resume(good.clone()).is_ok());
    // A vertex that does not exist.
    let mut out_of_range = good.clone();
    out_of_range.mesh.cells[0][0] = u32::MAX;
    let e = resume(out_of_range).err().unwrap().to_string();
    assert!(e.contains("does not exist"), "{e}");
    // Arrays of different lengths.
    let mut short = good.clone();
    short.mesh.target_area.pop();
    assert!(resume(short).err().unwrap().to_string().contains("length"));
    // A mesh whose invariants fail: a cell of two sides.
    let mut degenerate = good.clone();
    degenerate.mesh.cells[0].truncate(2);
    assert!(resume(degenerate).is_err());
    // Polarities that do not match propulsion.
    let mut still = good;
    still.polarity.clear();
    assert!(resume(still).is_err());
}

#[test]
fn a_run_with_longer_lags_continues_from_the_end_of_the_equilibration_bit_for_bit() {
    let short = spec(Integrator::Euler, 12.0);
    let kept = match run(&short, None, true) {
        Finished::Done(_, kept) => kept.expect("asked for"),
        Finished::Paused(_) => panic!("paused unasked"),
    };
    let equilibrated = *kept.equilibrated.expect("the run passed its equilibration");
    assert_eq!(
        (equilibrated.samples, equilibrated.sampler.is_none()),
        (0, true)
    );
    let mut long = spec(Integrator::Euler, 24.0);
    long.observe.t_lag_max = Some(16.0);
    // The end of the run cannot: its lags end at 8.
    assert_eq!(kept.last.continues(&long).unwrap_err().field, "checkpoint");
    // Nor can the end of the equilibration continue other dynamics.
    let mut hotter = long.clone();
    hotter.model.temperature = 0.02;
    assert!(equilibrated.continues(&hotter).is_err());
    let (continued, again) = done(run(&long, Some(equilibrated), true));
    assert_eq!(strip_wall(continued), strip_wall(run_job(&long).unwrap()));
    assert!(again.is_some());
}
