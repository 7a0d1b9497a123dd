use backlash::model::group::{kinematic_key, lane_order};
use backlash::study::Plan;
use std::path::Path;
#[test]
#[ignore]
fn scratch_keys() {
    let text = std::fs::read_to_string("studies/bench_1m.json").unwrap();
    let plan = Plan::from_text(&text, "x.json", Path::new(".")).unwrap();
    for _ in 0..3 {
        let t0 = std::time::Instant::now();
        let cases: Vec<_> = (0..8192u64).map(|i| plan.case(499712 + i)).collect();
        let t_case = t0.elapsed();
        let t0 = std::time::Instant::now();
        let keys: Vec<_> = cases.iter().map(|c| c.gun.as_ref().ok().map(kinematic_key)).collect();
        let t_key = t0.elapsed();
        let t0 = std::time::Instant::now();
        let ord: Vec<_> = cases.iter().map(|c| c.gun.as_ref().ok().map(lane_order)).collect();
        let t_ord = t0.elapsed();
        let t0 = std::time::Instant::now();
        let idx: Vec<_> = (0..8192u64).map(|i| plan.indices(499712 + i)).collect();
        let t_idx = t0.elapsed();
        println!(
            "case {:?} key {:?} order {:?} indices {:?} ({} {} {} {})",
            t_case,
            t_key,
            t_ord,
            t_idx,
            cases.len(),
            keys.len(),
            ord.len(),
            idx.len()
        );
    }
}
