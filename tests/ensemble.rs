//! The ensemble solver against the single-case path: every lane of an
//! ensemble ends with exactly the numbers its case has solved alone (every
//! reduction to the bit, the same steps, rejections and evaluations, the
//! same error for a case that fails), over 2 400 sampled guns that mix
//! every phase a lane can be in beside lanes in others: held in battery
//! for a while (a preload above the early bore force), counter-recoil
//! ending before the horizon or not, locked recoil, exits at different
//! times, pressures from a polynomial, a table and a charge, and lanes
//! that fail by the step limit beside lanes that do not. Whatever the
//! number of lanes and the order the cases come in, the numbers are the
//! same.

use backlash::gun::{spec, Gun};
use backlash::model::{Event, Model, State};
use backlash::reductions::{simulate, Reducer, Reductions};
use backlash::solve::ensemble::run_ensemble;
use backlash::solve::{Ends, Observer, Run, Segment, Simulation};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use serde_json::{json, Value};

fn set(v: &mut Value, k: &str, val: Value) {
    spec::set_field(v, k, val).unwrap_or_else(|e| panic!("{k}: {e}"));
}

/// A gun of the mix: case `i` from `rng`.
fn sampled(i: usize, rng: &mut ChaCha8Rng) -> Gun {
    let mut v = spec::paper();
    let u = |rng: &mut ChaCha8Rng, a: f64, b: f64| rng.random_range(a..b);
    set(&mut v, "k", json!(u(rng, 1.2e7, 2.4e7)));
    set(&mut v, "zeta", json!(u(rng, 0.02, 0.3)));
    set(&mut v, "e", json!(u(rng, -0.1, 0.1)));
    set(&mut v, "d", json!(u(rng, -0.6, 0.6)));
    set(&mut v, "m", json!(u(rng, 14.5, 16.5)));
    set(&mut v, "b", json!(u(rng, 0.004, 0.02)));
    set(&mut v, "recoil.K_b", json!(u(rng, 1000.0, 4000.0)));
    // Most recuperators return to battery well before the horizon; a slow
    // buffer (large K_cb) and a weak recuperator do not.
    set(&mut v, "recoil.K_cb", json!(if rng.random_bool(0.3) { u(rng, 2e5, 2e6) } else { u(rng, 1e4, 4e4) }));
    // A preload above the early bore force (A·p(0) ≈ 4.4e5 N) holds the
    // recoiling part in battery while the pressure rises.
    let f_f0 = if rng.random_bool(0.25) { u(rng, 5e5, 1.2e6) } else { u(rng, 1e4, 4e4) };
    set(&mut v, "recoil.F_f0", json!(f_f0));
    set(&mut v, "t_g", json!(u(rng, 0.006, 0.0092)));
    set(&mut v, "bore_moment", json!(["paper", "gas_momentum"][i % 2]));
    set(&mut v, "projectile_inertia", json!(["paper", "rigid_body", "none"][(i / 2) % 3]));
    set(&mut v, "x_R0", json!(u(rng, -0.2, 0.4)));
    set(&mut v, "x_p0", json!(u(rng, -0.3, 0.3)));
    set(&mut v, "gamma0", json!(u(rng, -1e-4, 1e-4)));
    set(&mut v, "gamma_dot0", json!(u(rng, -1e-3, 1e-3)));
    set(&mut v, "delta_M", json!(u(rng, -200.0, 200.0)));
    set(&mut v, "phi", json!(u(rng, 0.0, 1.2)));
    match i % 40 {
        // Locked recoil.
        3 | 23 => set(&mut v, "recoil", json!({"model": "locked"})),
        // A measured pressure (a look-up in the bore, its nodes as stops).
        7 => {
            let p = json!({"table": {"t": [0.0, 0.002, 0.004, 0.006, 0.02], "p": [3e7, 2.5e8, 2.9e8, 1.2e8, 2e7]}});
            set(&mut v, "pressure", p);
        }
        // A very stiff gear takes thousands of steps: it fails by the
        // step limit beside lanes that finish.
        11 => set(&mut v, "k", json!(5e10)),
        _ => {}
    }
    Gun::from_json(&v).unwrap_or_else(|e| panic!("case {i}: {e}"))
}

/// Guns whose pressure their charge gives, at sampled charge temperatures
/// and powder masses.
fn charged(n: usize, rng: &mut ChaCha8Rng) -> Vec<Gun> {
    (0..n)
        .map(|_| {
            let mut v = spec::paper();
            let o = v.as_object_mut().unwrap();
            o.remove("t_g");
            o.remove("omega");
            o.insert(
                "pressure".into(),
                json!({"interior_ballistics": {
                    "chamber_volume": 0.0125,
                    "travel": 4.5,
                    "charge_temperature": rng.random_range(253.15..323.15),
                    "powders": [{"powder": "14/7", "omega": rng.random_range(5.3..5.7)}]
                }}),
            );
            set(&mut v, "e", json!(rng.random_range(-0.1..0.1)));
            set(&mut v, "d", json!(rng.random_range(-0.6..0.6)));
            set(&mut v, "m", json!(rng.random_range(15.0..16.2)));
            Gun::from_json(&v).unwrap()
        })
        .collect()
}

/// A case's reductions, steps and the state it ends in.
type Outcome = Result<(Reductions, Run, End), String>;

/// The time and state a solve ends at, every component (the projectile's
/// travel and speed, frozen since it left the bore, among them), as bits.
type End = [u64; 7];

/// Records where a solve ends.
#[derive(Default)]
struct Final(End);

impl Observer for Final {
    fn wants_dense(&mut self, _: &Ends) -> bool {
        false
    }
    fn segment(&mut self, _: &Segment) {}
    fn finish(&mut self, t: f64, y: &State) {
        self.0 = std::array::from_fn(|i| if i == 0 { t.to_bits() } else { y[i - 1].to_bits() });
    }
}

/// A lane's observers: its reducer, and where it ends.
struct Lane(Reducer, Final);

impl Observer for Lane {
    fn start(&mut self, model: &Model, phase: backlash::model::Phase, t: f64, y: &State) {
        self.0.start(model, phase, t, y);
    }
    fn wants_dense(&mut self, ends: &Ends) -> bool {
        self.0.wants_dense(ends)
    }
    fn segment(&mut self, seg: &Segment) {
        self.0.segment(seg);
    }
    fn event(&mut self, event: Event, t: f64, y: &State) {
        self.0.event(event, t, y);
    }
    fn exit(&mut self, t: f64, y: &State) {
        self.0.exit(t, y);
    }
    fn finish(&mut self, t: f64, y: &State) {
        self.0.finish(t, y);
        self.1.finish(t, y);
    }
}

/// The events of a solve, in order.
#[derive(Default)]
struct Events(Vec<Event>);

impl Observer for Events {
    fn wants_dense(&mut self, _: &Ends) -> bool {
        false
    }
    fn segment(&mut self, _: &Segment) {}
    fn event(&mut self, event: Event, _: f64, _: &State) {
        self.0.push(event);
    }
}

/// The case solved alone, and its events.
fn alone(g: &Gun, sim: &Simulation) -> (Outcome, Vec<Event>) {
    let (mut events, mut end) = (Events::default(), Final::default());
    let r = simulate(g, sim, &mut [&mut events, &mut end]).map(|r| (r.reductions, r.run)).map_err(|e| e.to_string());
    (r.map(|(x, run)| (x, run, end.0)), events.0)
}

/// Every case solved in an ensemble of `lanes` lanes, in the order `order`.
fn in_ensemble(guns: &[Gun], sim: &Simulation, lanes: usize, order: &[usize]) -> Vec<Outcome> {
    let mut out: Vec<Option<Outcome>> = vec![None; guns.len()];
    let mut case = |i: usize| (Model::new(&guns[order[i]]), Lane(Reducer::new(sim), Final::default()));
    let mut ended = |i: usize, model: Model, lane: Lane, outcome: Result<Run, backlash::solve::CaseError>| {
        let g = &guns[order[i]];
        let o = outcome.map(|run| (lane.0.finish_for(g, &model), run, lane.1 .0)).map_err(|e| e.to_string());
        assert!(out[order[i]].replace(o).is_none(), "case {} ended twice", order[i]);
    };
    run_ensemble(sim, lanes, guns.len(), &mut case, &mut ended);
    out.into_iter().enumerate().map(|(i, o)| o.unwrap_or_else(|| panic!("case {i} never ended"))).collect()
}

fn same(a: &Outcome, b: &Outcome) -> Result<(), String> {
    match (a, b) {
        (Ok((ra, runa, enda)), Ok((rb, runb, endb))) => {
            for ((name, x), (_, y)) in ra.values().iter().zip(rb.values().iter()) {
                if x.to_bits() != y.to_bits() {
                    return Err(format!("{name}: ensemble {x:e}, alone {y:e}"));
                }
            }
            if runa != runb {
                return Err(format!("steps: ensemble {runa:?}, alone {runb:?}"));
            }
            if enda != endb {
                return Err(format!("end state: ensemble {enda:x?}, alone {endb:x?}"));
            }
            Ok(())
        }
        (Err(x), Err(y)) if x == y => Ok(()),
        _ => Err(format!("ensemble {a:?}, alone {b:?}")),
    }
}

#[test]
fn every_lane_is_its_case_solved_alone_to_the_bit_whatever_its_neighbours() {
    let mut rng = ChaCha8Rng::seed_from_u64(37);
    let mut guns: Vec<Gun> = (0..2300).map(|i| sampled(i, &mut rng)).collect();
    guns.extend(charged(100, &mut rng));
    // A step limit the very stiff gears exceed and the others do not.
    let sim = Simulation { max_steps: 1000, ..Simulation::default() };
    let (alone, events): (Vec<Outcome>, Vec<Vec<Event>>) = guns.iter().map(|g| alone(g, &sim)).unzip();

    // The mix is what it claims to be.
    let models: Vec<Model> = guns.iter().map(Model::new).collect();
    let failed = alone.iter().filter(|o| o.as_ref().is_err_and(|e| e.contains("steps"))).count();
    assert!((30..=58).contains(&failed), "{failed} cases fail by the step limit");
    let held = models.iter().filter(|m| m.initial_phase().motion == backlash::model::Motion::Held).count();
    assert!(held > 400, "{held} cases start held in battery");
    let recoiled = events.iter().filter(|e| e.contains(&Event::RecoilStops)).count();
    let returned = events.iter().filter(|e| e.contains(&Event::ReachesBattery)).count();
    assert!(
        returned > 100 && returned + 100 < recoiled,
        "{returned} of {recoiled} return to battery within the horizon"
    );
    let exits: std::collections::BTreeSet<u64> = guns.iter().map(|g| g.t_g.to_bits()).collect();
    assert!(exits.len() > 2000, "{} exit times", exits.len());

    let order: Vec<usize> = (0..guns.len()).collect();
    let got = in_ensemble(&guns, &sim, 256, &order);
    for (i, (a, b)) in got.iter().zip(&alone).enumerate() {
        same(a, b).unwrap_or_else(|e| panic!("case {i}: {e}"));
    }
    // Other lanes, other neighbours, another order: the same numbers.
    let mut shuffled = order.clone();
    shuffled.reverse();
    shuffled.swap(3, 1000);
    let again = in_ensemble(&guns, &sim, 13, &shuffled);
    for (i, (a, b)) in again.iter().zip(&alone).enumerate() {
        same(a, b).unwrap_or_else(|e| panic!("case {i}, 13 lanes: {e}"));
    }
}

#[test]
fn lanes_of_charges_each_look_up_their_own_trajectory() {
    // Every lane's bore force comes from its own charge (looked up for the
    // lanes together, each lane keeping the trajectory step its last time
    // lay in): lanes refilled with other charges, moved to the front as
    // the last ones finish, their stages hopping between the steps of
    // their trajectories. Each case must still be its case alone.
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let guns = charged(300, &mut rng);
    let sim = Simulation::default();
    let alone: Vec<Outcome> = guns.iter().map(|g| alone(g, &sim).0).collect();
    let mut order: Vec<usize> = (0..guns.len()).collect();
    for lanes in [7, 64] {
        let got = in_ensemble(&guns, &sim, lanes, &order);
        for (i, (a, b)) in got.iter().zip(&alone).enumerate() {
            same(a, b).unwrap_or_else(|e| panic!("case {i}, {lanes} lanes: {e}"));
        }
        order.reverse();
    }
}

/// A study the runner puts in ensemble lanes (its cases share no
/// kinematics), with and without series: every row is the case's own solve
/// (`solve_case`), its series too, and the rows do not depend on the path.
#[test]
fn the_runner_s_rows_of_a_sampled_study_are_each_case_s_own_with_or_without_series() {
    use backlash::runner::{solve_case, solve_cases};
    use backlash::study::Plan;
    let dir = tempfile::tempdir().unwrap();
    let study = dir.path().join("s.json");
    std::fs::write(
        &study,
        r#"{"name": "s", "sample": {"design": "lhs", "n": 300, "seed": 3, "params": {
            "recoil.K_b": {"uniform": [1500, 3000]}, "m": {"uniform": [14.5, 16.5]},
            "k": {"uniform": [1.2e7, 2.4e7]}, "d": {"uniform": [-0.6, 0.6]}}},
            "simulation": {"accuracy": false}}"#,
    )
    .unwrap();
    let plan = Plan::from_file(&study).unwrap();
    for dt in [None, Some(1e-3)] {
        let rows = solve_cases(&plan, 0..300, dt, &|_| {});
        assert_eq!(rows.len(), 300);
        for (id, (row, series)) in rows.iter().enumerate() {
            let (alone, alone_series) = solve_case(&plan, id as u64, dt);
            let (a, b) = (row.outcome.as_ref().unwrap(), alone.outcome.as_ref().unwrap());
            // Series studies go through the single-case path; without
            // series, the ensemble gives the same bits.
            for ((name, x), (_, y)) in a.values().iter().zip(b.values().iter()) {
                assert!(x.to_bits() == y.to_bits(), "case {id}, dt {dt:?}, {name}: run {x:e}, alone {y:e}");
            }
            assert_eq!(series.t, alone_series.t, "case {id}: series times");
            assert_eq!(series.gamma, alone_series.gamma, "case {id}: series γ");
        }
    }
}
