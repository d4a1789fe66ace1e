//! Writes seed inputs for the state fuzzer: a serialized FMU state of a
//! running start-up, and its bare payload.
use dht::fmi2::state::{serialize, Snapshot};
use dht::fmi2::State;
use dht::simulation::Simulation;
use dht::variables::vr;

fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).expect("output directory"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut sim = Simulation::new(0);
    sim.set_real(vr::PUMP_SPEED, 151.42476590302803).unwrap();
    sim.initialize().unwrap();
    for k in 0..30 {
        sim.do_step(k as f64 * 1e-3, 1e-3).unwrap();
    }
    let snap = Snapshot {
        last_successful_time: sim.time,
        sim,
        state: State::StepComplete,
    };
    let blob = serialize(&snap).unwrap();
    let payload = postcard::to_allocvec(&snap).unwrap();
    std::fs::write(dir.join("seed_blob"), &blob).unwrap();
    std::fs::write(dir.join("seed_payload"), &payload).unwrap();
    println!(
        "wrote seeds ({} and {} bytes) to {}",
        blob.len(),
        payload.len(),
        dir.display()
    );
}
