//! A cross-kind live swap from a poorly adapted controller is bumpless: the default scenario
//! hands over from L1 to MRAC at 2 s and back to L1 at 5 s (MRAC has had 3 s to adapt, far
//! from its converged gains); at each switch the new controller's first field is the applied
//! one within 1 % of the actuator's field range E_max. Lockstep, so the run is the same on
//! every machine.

mod common;

use common::{group, hysteron, summary, tempdir};

const FIELD_MAX: f64 = 1.8e6; // [plant.actuator] field_max of configs/default.toml

#[test]
fn cross_kind_swaps_from_a_poorly_adapted_controller_are_bumpless() {
    let dir = tempdir();
    let config = dir.path().join("swaps.toml");
    let mut text = runtime::config::DEFAULT_CONFIG.to_string();
    text.push_str(
        "\n[[swap]]\nat_s = 2.0\ncontroller = \"mrac\"\n\n[[swap]]\nat_s = 5.0\ncontroller = \"l1\"\n",
    );
    std::fs::write(&config, text).unwrap();
    let out = dir.path().join("run");
    let g = group("bumpless");
    let o = hysteron()
        .arg("up")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .args(["--set", &format!("group.name={g}")])
        .args([
            "--set",
            "group.mode=lockstep",
            "--set",
            "group.duration_s=7",
        ])
        .args(["--set", "record.plots=false"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    let swaps = s["swaps"].as_array().expect("swaps");
    assert_eq!(swaps.len(), 2, "{swaps:?}");
    for w in swaps {
        let what = format!("{} → {}", w["from"], w["to"]);
        assert_eq!(w["outcome"], "confirmed", "{what}: {w}");
        let jump = w["jump"].as_f64().expect("jump");
        assert!(
            jump <= 0.01 * FIELD_MAX,
            "{what}: the field jumped {jump} V/m at the switch (more than 1 % of {FIELD_MAX})"
        );
    }
}
