//! The batched solver against the single-case path: a group of one takes the
//! same steps and agrees to rounding (1e-12 relative; its kernels fuse
//! multiply-adds and take 1/J without a division, the single case does
//! neither), and every case of a large mixed group agrees with its
//! single-case solve within 1e-7 relative (1e-12 absolute near 0).

use backlash::gun::{spec, Gun};
use backlash::model::group::{kinematic_key, same_kinematics, Group};
use backlash::model::{State, S, V, V_P, X};
use backlash::reductions::group::simulate_group;
use backlash::reductions::{simulate, Reductions};
use backlash::series::{GroupSampler, Sampler};
use backlash::solve::Simulation;
use backlash::solve::{Ends, Observer, Segment};

fn gun(sets: &[(&str, String)]) -> Gun {
    let mut v = spec::paper();
    for (k, val) in sets {
        let parsed = spec::parse_value(k, val).unwrap();
        spec::set_field(&mut v, k, parsed).unwrap();
    }
    Gun::from_json(&v).unwrap()
}

fn same_bits(a: &Reductions, b: &Reductions) -> bool {
    a.values().iter().zip(b.values().iter()).all(|((_, x), (_, y))| x.to_bits() == y.to_bits())
}

#[test]
fn a_group_of_one_takes_the_single_case_s_steps_and_agrees_to_rounding() {
    let sim = Simulation::default();
    let variants: Vec<Vec<(&str, String)>> = vec![
        vec![],
        vec![("bore_moment", "gas_momentum".into())],
        vec![("projectile_inertia", "rigid_body".into())],
        vec![("projectile_inertia", "none".into()), ("recoil.model", "locked".into())],
        vec![("e", "-0.1".into()), ("d", "0.6".into()), ("zeta", "0.02".into())],
        vec![("x_R0", "0.3".into()), ("x_p0", "-0.2".into()), ("delta_M", "150".into()), ("gamma0", "1e-4".into())],
        vec![("recoil", r#"{"model": "table", "t": [0, 0.002, 0.003, 1.0], "F_R": [2e6, 2e6, 6e4, 6e4]}"#.into())],
    ];
    for set in &variants {
        let g = gun(set);
        let single = simulate(&g, &sim, &mut []).unwrap();
        let (batched, run) = simulate_group(&Group::new(&[&g]), &sim, &mut []).unwrap();
        // Measured: 1e-14 to 1e-13 relative, from the group kernels' fused
        // multiply-adds and reciprocal (the shared kinematics too, through
        // the combinations); the steps are the same.
        agree(&batched[0], &single.reductions, 1e-12, 1e-20).unwrap_or_else(|e| panic!("{set:?}: {e}"));
        assert!(
            !same_bits(&single.reductions, &batched[0]),
            "{set:?}: the group's arithmetic is not the single case's"
        );
        assert_eq!(single.run, run, "{set:?}: the same steps, rejections and evaluations");
    }
}

/// Agreement of two reductions: `rel` relative, or `abs` absolute for
/// values near 0.
fn agree(a: &Reductions, b: &Reductions, rel: f64, abs: f64) -> Result<(), String> {
    for ((name, x), (_, y)) in a.values().iter().zip(b.values().iter()) {
        if x.is_nan() && y.is_nan() {
            continue;
        }
        let d = (x - y).abs();
        if !(d <= rel * x.abs().max(y.abs()) || d <= abs) {
            return Err(format!("{name}: batched {x:e}, single {y:e}, difference {d:e}"));
        }
    }
    Ok(())
}

/// A few hundred varied cases that share the default kinematics: both
/// `bore_moment`s, the three `projectile_inertia`s, both signs of e and d,
/// ζ from 0.02 to 0.5, several k.
fn varied() -> Vec<Gun> {
    let mut out = Vec::new();
    for bm in ["paper", "gas_momentum"] {
        for pi in ["paper", "rigid_body", "none"] {
            for (k, zeta) in [("1.4e7", "0.02"), ("1.8e7", "0.1"), ("2.2e7", "0.3"), ("1.6e7", "0.5")] {
                for e in ["-0.06", "-0.015", "0.03", "0.1"] {
                    for d in ["-0.6", "-0.03", "0.015", "0.3"] {
                        out.push(gun(&[
                            ("bore_moment", bm.into()),
                            ("projectile_inertia", pi.into()),
                            ("k", k.into()),
                            ("zeta", zeta.into()),
                            ("e", e.into()),
                            ("d", d.into()),
                        ]));
                    }
                }
            }
        }
    }
    out
}

/// Every case of large mixed groups against its single-case solve.
fn batched_against_single(sim: &Simulation, rel: f64, abs: f64) -> usize {
    let guns = varied();
    let refs: Vec<&Gun> = guns.iter().collect();
    let mut checked = 0;
    let mut failures = Vec::new();
    // In groups of the runner's largest size, 256 lanes (and the 128 left).
    for chunk in refs.chunks(backlash::runner::GROUP_LANES) {
        let (batched, _) = simulate_group(&Group::new(chunk), sim, &mut []).unwrap();
        for (g, b) in chunk.iter().zip(&batched) {
            let single = simulate(g, sim, &mut []).unwrap().reductions;
            if let Err(m) = agree(b, &single, rel, abs) {
                failures.push(format!(
                    "k {} zeta {} e {} d {} {:?} {:?}: {m}",
                    g.k,
                    g.zeta0(),
                    g.e,
                    g.d,
                    g.bore_moment,
                    g.projectile_inertia
                ));
            }
            checked += 1;
        }
    }
    assert!(failures.is_empty(), "{} of {checked} cases disagree:\n{}", failures.len(), failures.join("\n"));
    checked
}

#[test]
fn every_case_of_a_large_group_agrees_with_its_single_solve() {
    // At the study tolerances of the figures (rtol 1e-10), the bound the docs
    // state: 1e-7 relative or 1e-12 absolute, on every reduction.
    let tight = Simulation { rtol: 1e-10, atol: 1e-14, ..Simulation::default() };
    assert_eq!(batched_against_single(&tight, 1e-7, 1e-12), 384);
}

#[test]
fn at_the_default_tolerance_the_paths_differ_by_the_single_path_s_own_error() {
    // rtol 1e-8: every value within 1e-7 relative; values that pass near 0
    // (γ̇ at exit of some layouts is 1e-4 of its scale) within 2e-10 absolute,
    // which is rtol × the component's scale, the error either path may have.
    assert_eq!(batched_against_single(&Simulation::default(), 1e-7, 2e-10), 384);
}

#[test]
fn a_group_whose_cases_differ_in_every_rotation_field_agrees_with_their_single_solves() {
    // Groups usually share all but k, c, d and e, and hold the rest as one
    // value each; here every lane has its own J_k0, x_R0, x_p0, ΔM, ρ, γ0,
    // bore_moment and projectile_inertia, so the group keeps them as arrays.
    let sim = Simulation { rtol: 1e-10, atol: 1e-14, ..Simulation::default() };
    let mut guns = Vec::new();
    for i in 0..48 {
        let pick = |v: &[&str]| v[i % v.len()].to_string();
        guns.push(gun(&[
            ("bore_moment", pick(&["paper", "gas_momentum"])),
            ("projectile_inertia", pick(&["paper", "rigid_body", "none"])),
            ("J_k0", pick(&["2155", "1800", "2600", "2300", "2000"])),
            ("x_R0", pick(&["0", "0.2", "-0.15", "0.35"])),
            ("x_p0", pick(&["0", "-0.3", "0.1"])),
            ("delta_M", pick(&["0", "120", "-80", "40", "0", "15", "-5"])),
            ("rho", pick(&["1000", "300", "5000", "800", "1500"])),
            ("gamma0", pick(&["0", "1e-4", "-5e-5"])),
            ("e", pick(&["-0.06", "0.03", "0.1", "0.015", "-0.02", "0"])),
            ("d", pick(&["-0.3", "0.03", "0.6", "-0.015", "0.2", "-0.6", "0.1"])),
        ]));
    }
    let refs: Vec<&Gun> = guns.iter().collect();
    let (batched, _) = simulate_group(&Group::new(&refs), &sim, &mut []).unwrap();
    for (i, (g, b)) in guns.iter().zip(&batched).enumerate() {
        let single = simulate(g, &sim, &mut []).unwrap().reductions;
        if let Err(m) = agree(b, &single, 1e-7, 1e-12) {
            panic!("case {i}: {m}");
        }
    }
}

#[test]
fn a_group_is_as_accurate_as_its_cases_alone() {
    // Step control over the group keeps every case's local error within its
    // own tolerance, so against a 1000× tighter single solve the batched
    // errors are within the tolerance's reach for every value and, summed
    // over the cases, no larger than the single solves'. (A control that
    // watched only some lanes would fail both.)
    let sim = Simulation::default();
    let reference = Simulation { rtol: 1e-11, atol: 1e-15, ..sim };
    let guns = varied();
    let refs: Vec<&Gun> = guns.iter().step_by(3).collect();
    let (batched, _) = simulate_group(&Group::new(&refs), &sim, &mut []).unwrap();
    let (mut sum_b, mut sum_s, mut n) = (0.0, 0.0, 0);
    for (g, b) in refs.iter().zip(&batched) {
        let exact = simulate(g, &reference, &mut []).unwrap().reductions;
        let single = simulate(g, &sim, &mut []).unwrap().reductions;
        let scale = exact.abs_max;
        for (((name, xb), (_, xs)), (_, xe)) in b.values().iter().zip(single.values().iter()).zip(exact.values().iter())
        {
            if xe.is_nan() || !name.starts_with("gamma") {
                continue;
            }
            // Angles against the case's amplitude, rates against ω·amplitude.
            let s = if name.starts_with("gamma_dot") { scale * 2.0 * std::f64::consts::PI * b.f_n0_hz } else { scale };
            let (eb, es) = ((xb - xe).abs() / s, (xs - xe).abs() / s);
            assert!(eb <= 10.0 * sim.rtol, "{name}: batched error {eb:e} of the scale");
            sum_b += eb;
            sum_s += es;
            n += 1;
        }
    }
    eprintln!("{n} values: mean scaled error batched {:.2e}, single {:.2e}", sum_b / n as f64, sum_s / n as f64);
    assert!(n >= 500);
    assert!(sum_b <= sum_s, "batched {sum_b:e} vs single {sum_s:e}");
}

/// s, v, X, V of a case every millisecond, from the dense output.
fn kinematics(g: &Gun) -> Vec<f64> {
    struct Probe(Vec<f64>, usize);
    impl Observer for Probe {
        fn wants_dense(&mut self, e: &Ends) -> bool {
            (self.1 as f64) * 1e-3 <= e.tb
        }
        fn segment(&mut self, seg: &Segment) {
            while (self.1 as f64) * 1e-3 <= seg.ends.tb {
                let t = self.1 as f64 * 1e-3;
                let y: State = if t == seg.ends.tb { *seg.ends.yb } else { seg.dense.unwrap().eval(t) };
                self.0.extend([S, V_P, X, V].map(|i| y[i]));
                self.1 += 1;
            }
        }
    }
    let sim = Simulation { t_end: 0.3, rtol: 1e-11, atol: 1e-15, ..Simulation::default() };
    let mut p = Probe(Vec::new(), 1);
    simulate(g, &sim, &mut [&mut p]).unwrap();
    p.0
}

/// Whether two kinematic histories differ by more than integration error
/// (the step sequence, and so the last digits, follow γ as well).
fn differ(a: &[f64], b: &[f64]) -> bool {
    a.len() != b.len() || a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-8 * x.abs().max(y.abs()) + 1e-12)
}

#[test]
fn the_kinematic_key_holds_exactly_the_fields_the_kinematics_depend_on() {
    let base = Gun::paper();
    let key = kinematic_key(&base);
    // Every gun field, changed a little: in the key exactly when s, v, X, V
    // change.
    let fields: Vec<(&str, &str)> = vec![
        ("m", "15.0"),
        ("M", "1500"),
        ("omega", "5.0"),
        ("A", "0.008"),
        ("J_k0", "2000"),
        ("rho", "800"),
        ("phi", "0.6"),
        ("phi1", "1.05"),
        ("b", "0.012"),
        ("k", "1.6e7"),
        ("e", "0.05"),
        ("d", "-0.1"),
        ("t_g", "0.0085"),
        ("zeta", "0.2"),
        ("c", "50000"),
        ("delta_M", "100"),
        ("x_R0", "0.2"),
        ("x_p0", "-0.3"),
        ("gamma0", "1e-4"),
        ("gamma_dot0", "0.01"),
        ("g", "9.7"),
        ("bore_moment", "gas_momentum"),
        ("projectile_inertia", "rigid_body"),
        ("recoil.F_f0", "25000"),
        ("recoil.k_f", "50000"),
        ("recoil.F_T", "4000"),
        ("recoil.K_b", "2500"),
        ("recoil.K_cb", "30000"),
        ("recoil.model", "locked"),
        ("pressure.0", "5.5501e7"),
        ("pressure.1", "-8.56001e10"),
        ("pressure.2", "1.680001e14"),
        ("pressure.3", "-5.540001e16"),
        ("pressure.4", "6.790001e18"),
        ("pressure.5", "-2.880001e20"),
    ];
    let kin = kinematics(&base);
    for (f, v) in fields {
        let g = gun(&[(f, v.into())]);
        let moved = differ(&kinematics(&g), &kin);
        let in_key = kinematic_key(&g) != key;
        assert_eq!(moved, in_key, "`{f}`: kinematics changed {moved}, key changed {in_key}");
        // The runner's comparison of fields says what the keys say.
        assert_eq!(same_kinematics(&g, &base), !in_key, "`{f}`");
        assert_eq!(same_kinematics(&base, &g), !in_key, "`{f}`");
    }
    let mut zero = base.clone();
    zero.pressure = poly_with_last(&zero.pressure, 0.0);
    let mut minus_zero = base.clone();
    minus_zero.pressure = poly_with_last(&minus_zero.pressure, -0.0);
    assert_eq!(kinematic_key(&zero), kinematic_key(&minus_zero));
    assert!(same_kinematics(&zero, &minus_zero));
    // A tabulated F_R is in the key by its values.
    let t1 = gun(&[("recoil", r#"{"model": "table", "t": [0, 1], "F_R": [6e4, 6e4]}"#.into())]);
    let t2 = gun(&[("recoil", r#"{"model": "table", "t": [0, 1], "F_R": [6e4, 7e4]}"#.into())]);
    assert_ne!(kinematic_key(&t1), kinematic_key(&t2));
    assert!(!same_kinematics(&t1, &t2) && same_kinematics(&t1, &t1.clone()));
    assert!(!same_kinematics(&t1, &base));
    assert!(differ(&kinematics(&t1), &kinematics(&t2)));
}

#[test]
fn a_failing_case_fails_alone_in_the_runner() {
    use backlash::runner::{solve_case, solve_cases};
    use backlash::study::Plan;
    // x_R0 = 1 m with J_k0 = 900: J(t) = J_k0 + M(X² − 2 x_R0 X) reaches 0
    // during recoil for the smallest J_k0 only. The other cases share the
    // kinematics and are solved as a group; the bad one must not take them
    // down, and every row must equal its case solved alone.
    let text = r#"{
        "name": "fails",
        "set": { "x_R0": 1.0 },
        "grid": { "J_k0": [900, 2155, 3000], "d": [-0.03, 0.03, 0.3] }
    }"#;
    let plan = Plan::from_text(text, "fails.json", std::path::Path::new(".")).unwrap();
    let rows = solve_cases(&plan, 0..plan.n_cases, Some(1e-3), &|_| {});
    assert_eq!(rows.len(), 9);
    for (id, (row, series)) in rows.iter().enumerate() {
        assert_eq!(row.id, id as u64);
        let (alone, alone_series) = solve_case(&plan, id as u64, Some(1e-3));
        match (&row.outcome, &alone.outcome) {
            (Err(a), Err(b)) => {
                assert_eq!(a, b);
                assert!(a.contains("J(t)"), "{a}");
                assert!(series.is_empty());
            }
            (Ok(a), Ok(b)) => {
                agree(a, b, 1e-7, 2e-10).unwrap();
                assert_eq!(series.len(), alone_series.len());
                assert!(series.case_id.iter().all(|&c| c == id as u64));
            }
            (a, b) => panic!("case {id}: batched {a:?}, alone {b:?}"),
        }
    }
    assert!(rows[..3].iter().all(|(r, _)| r.outcome.is_err()), "the J_k0 = 900 cases fail");
    assert!(rows[3..].iter().all(|(r, _)| r.outcome.is_ok()));
}

#[test]
fn group_series_match_the_single_case_series() {
    let guns = [gun(&[("d", "0.3".into())]), gun(&[("d", "-0.03".into()), ("zeta", "0.3".into())]), Gun::paper()];
    let refs: Vec<&Gun> = guns.iter().collect();
    let sim = Simulation::default();
    let dt = 2.5e-4;
    let mut group_rows: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); guns.len()];
    {
        let mut sampler = GroupSampler::new(dt, |l, t, g, gd| group_rows[l].push((t, g, gd)));
        simulate_group(&Group::new(&refs), &sim, &mut [&mut sampler]).unwrap();
    }
    for (g, rows) in guns.iter().zip(&group_rows) {
        let mut single: Vec<(f64, f64, f64)> = Vec::new();
        let mut sampler = Sampler::new(dt, |p| single.push((p.t, p.y[0], p.y[1])));
        simulate(g, &sim, &mut [&mut sampler]).unwrap();
        assert_eq!(rows.len(), single.len());
        assert_eq!(rows.len(), 2001);
        let scale = single.iter().fold(0.0f64, |m, r| m.max(r.1.abs()));
        for (a, b) in rows.iter().zip(&single) {
            assert_eq!(a.0, b.0, "the same sample times");
            assert!((a.1 - b.1).abs() <= 1e-7 * scale, "γ at t = {}: {} vs {}", a.0, a.1, b.1);
        }
    }
    // A group of one samples at the single case's times what it does, to
    // rounding (its steps are the same).
    let mut one: Vec<(f64, f64, f64)> = Vec::new();
    {
        let mut sampler = GroupSampler::new(dt, |_, t, g, gd| one.push((t, g, gd)));
        simulate_group(&Group::new(&refs[..1]), &sim, &mut [&mut sampler]).unwrap();
    }
    let mut single: Vec<(f64, f64, f64)> = Vec::new();
    let mut sampler = Sampler::new(dt, |p| single.push((p.t, p.y[0], p.y[1])));
    simulate(&guns[0], &sim, &mut [&mut sampler]).unwrap();
    assert_eq!(one.len(), single.len());
    let scale = single.iter().fold(0.0f64, |m, r| m.max(r.1.abs()));
    let rate = single.iter().fold(0.0f64, |m, r| m.max(r.2.abs()));
    for (a, b) in one.iter().zip(&single) {
        assert_eq!(a.0.to_bits(), b.0.to_bits(), "the same sample times");
        assert!((a.1 - b.1).abs() <= 1e-12 * scale, "γ at t = {}: {} vs {}", a.0, a.1, b.1);
        assert!((a.2 - b.2).abs() <= 1e-12 * rate, "γ̇ at t = {}: {} vs {}", a.0, a.2, b.2);
    }
}

#[test]
fn the_progress_rate_is_whole_cases_per_second() {
    use backlash::runner::thousands;
    assert_eq!(thousands(14_701.448_5), "14,701");
    assert_eq!(thousands(250_000.6), "250,001");
    assert_eq!(thousands(999.4), "999");
    assert_eq!(thousands(1_234_567.0), "1,234,567");
    assert_eq!(thousands(0.2), "0");
}

/// The dense output built for some lanes of a group (gathering only the
/// stages it reads) is the whole group's dense output on those lanes, bit
/// for bit, over several steps.
#[test]
fn the_dense_output_of_some_lanes_is_the_whole_group_s_bit_for_bit() {
    use backlash::integrator::{Lanes, Settings, Stepper, SubsetDense, DOP853};
    let mut guns = Vec::new();
    for k in ["1.2e7", "2.4e7"] {
        for zeta in ["0.02", "0.3"] {
            for e in ["-0.1", "0.05"] {
                for d in ["-0.6", "0.2", "0.6"] {
                    let sets = [("k", k.to_string()), ("zeta", zeta.into()), ("e", e.into()), ("d", d.into())];
                    guns.push(gun(&sets));
                }
            }
        }
    }
    let refs: Vec<&Gun> = guns.iter().collect();
    let group = Group::new(&refs);
    let settings = Settings { rtol: 1e-8, atol: 1e-12, ..Settings::default() };
    let mut rk: Stepper<Lanes> = Stepper::with_template(&DOP853, settings, &group.zeros());
    let mut f = group.system(group.lead.initial_phase());
    let t_g = group.lead.gun.t_g;
    rk.restart(&mut f, 0.0, group.initial_state(), t_g).unwrap();
    let lanes = [1, 4, 5, 9, 17, 23];
    let mut sub = SubsetDense::new(&group.zeros());
    for _ in 0..6 {
        rk.step(&mut f, t_g).unwrap();
        sub.compute(&rk, &mut f, &lanes);
        let full = rk.dense(&mut f).clone();
        let part = sub.interpolant();
        for (i, &l) in lanes.iter().enumerate() {
            for comp in 0..2 {
                for x in [0.0, 0.125, 0.37, 0.9, 1.0] {
                    let t = full.t0 + x * full.h;
                    let a = part.component(part.start().index(comp, i), t);
                    let b = full.component(full.start().index(comp, l), t);
                    assert_eq!(a.to_bits(), b.to_bits(), "lane {l}, component {comp}, t = {t}: {a} against {b}");
                }
            }
        }
    }
}

#[test]
fn the_runner_cuts_a_kinematics_into_groups_of_cases_that_respond_alike() {
    use backlash::model::group::lane_order;
    use backlash::runner::{solve_cases, GROUP_LANES};
    use backlash::study::Plan;
    // 2 k × 4 ζ × 9 e × 15 d = 1080 cases of one kinematics, d fastest.
    let text = r#"{
        "name": "order",
        "grid": {
            "k": [1.4e7, 2.2e7],
            "zeta": { "linspace": [0.05, 0.3, 4] },
            "e": { "linspace": [-0.1, 0.1, 9] },
            "d": { "linspace": [-0.6, 0.6, 15] }
        }
    }"#;
    let plan = Plan::from_text(text, "order.json", std::path::Path::new(".")).unwrap();
    let n = plan.n_cases as usize;
    let guns: Vec<Gun> = (0..n as u64).map(|i| plan.gun(i).unwrap()).collect();
    let key = |i: usize| lane_order(&guns[i]);
    let mut sorted: Vec<usize> = (0..n).collect();
    let lex = |a: [f64; 4], b: [f64; 4]| a.iter().zip(&b).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne());
    sorted.sort_by(|&a, &b| lex(key(a), key(b)).unwrap_or(std::cmp::Ordering::Equal));
    // Each case's numbers are those of its group: the cases next to it in
    // lane order, GROUP_LANES at a time.
    let rows = solve_cases(&plan, 0..plan.n_cases, None, &|_| {});
    let mut lane_steps = [0u64; 2];
    for (which, order) in [sorted, (0..n).collect()].iter().enumerate() {
        let mut differ = 0;
        for piece in order.chunks(GROUP_LANES) {
            let mut piece = piece.to_vec();
            piece.sort_unstable();
            let refs: Vec<&Gun> = piece.iter().map(|&i| &guns[i]).collect();
            let (red, run) = simulate_group(&Group::new(&refs), &plan.sim, &mut []).unwrap();
            lane_steps[which] += run.stats.accepted * piece.len() as u64;
            for (&i, r) in piece.iter().zip(&red) {
                let row = rows[i].0.outcome.as_ref().unwrap();
                if which == 0 {
                    assert!(same_bits(row, r), "case {i}: the runner's row is not its lane-order group's");
                    let alone = simulate(&guns[i], &plan.sim, &mut []).unwrap().reductions;
                    // At the default tolerance, as in the test above.
                    agree(row, &alone, 1e-7, 2e-10).unwrap_or_else(|e| panic!("case {i}: {e}"));
                } else {
                    differ += usize::from(!same_bits(row, r));
                }
            }
        }
        if which == 1 {
            assert!(differ > n / 2, "groups in case order would give other numbers ({differ} of {n} differ)");
        }
    }
    // The point of the order: fewer steps for the same cases.
    assert!(lane_steps[0] < lane_steps[1], "lane order {} lane-steps, case order {}", lane_steps[0], lane_steps[1]);
}

/// The γ̈ kernel takes 1/J by a seeded reciprocal valid for 2^-100 ≤ J ≤
/// 2^100 and by a division outside; a lane outside sends the whole group
/// down the second path. Every lane's γ̈ is still what it is alone, to the
/// bit, in the bore and after exit, so a case's numbers never depend on
/// the cases grouped with it.
#[test]
fn a_lane_s_acceleration_does_not_depend_on_its_group() {
    use backlash::model::group::{L_GAMMA, L_GAMMA_DOT};
    // J = J_k0 at all times: the recoil locked, the projectile's inertia off.
    let base = [("recoil.model", "locked".to_string()), ("projectile_inertia", "none".into())];
    let with = |sets: &[(&str, &str)]| {
        let mut v: Vec<(&str, String)> = base.to_vec();
        v.extend(sets.iter().map(|(k, x)| (*k, x.to_string())));
        gun(&v)
    };
    let guns = [
        with(&[("d", "0.3")]),
        with(&[("J_k0", "1e-35"), ("c", "1e-30")]),
        with(&[("J_k0", "3e33"), ("zeta", "0.05")]),
        with(&[("e", "-0.07"), ("d", "-0.2")]),
    ];
    let rhs_of = |gs: &[&Gun], bore_out: bool| -> Vec<f64> {
        let group = Group::new(gs);
        let mut y = group.initial_state();
        for l in 0..gs.len() {
            y.comp_mut(L_GAMMA)[l] = 1e-4 * (l as f64 + 1.0);
            y.comp_mut(L_GAMMA_DOT)[l] = -2e-3 * (l as f64 + 0.5);
        }
        let p = group.lead.initial_phase();
        let (phase, t) = if bore_out { (group.lead.after_exit(p), 0.02) } else { (p, 1e-3) };
        let mut dy = group.zeros();
        group.rhs(phase, t, &y, &mut dy);
        dy.comp(L_GAMMA_DOT).to_vec()
    };
    for bore_out in [false, true] {
        let all: Vec<&Gun> = guns.iter().collect();
        let together = rhs_of(&all, bore_out);
        for (l, g) in guns.iter().enumerate() {
            // The same lane (same index, so the same γ, γ̇) among copies of
            // the first gun: the fast path unless the lane itself is
            // outside the range, and uniform constants where `together`
            // has per-lane ones.
            let mut mates: Vec<&Gun> = vec![&guns[0]; l + 1];
            mates[l] = g;
            let alone = rhs_of(&mates, bore_out);
            assert_eq!(
                together[l].to_bits(),
                alone[l].to_bits(),
                "lane {l} (exit {bore_out}): {} vs {}",
                together[l],
                alone[l]
            );
        }
        // The fast-range lanes of a group without the extreme ones.
        let ordinary = rhs_of(&[&guns[0]], bore_out);
        assert_eq!(together[0].to_bits(), ordinary[0].to_bits());
        assert!(together.iter().all(|x| x.is_finite() && *x != 0.0), "{together:?}");
    }
}

/// The polynomial pressure with its last coefficient replaced.
fn poly_with_last(p: &backlash::gun::Pressure, a5: f64) -> backlash::gun::Pressure {
    match p {
        backlash::gun::Pressure::Polynomial(a) => {
            let mut a = *a;
            a[5] = a5;
            backlash::gun::Pressure::Polynomial(a)
        }
        other => other.clone(),
    }
}
