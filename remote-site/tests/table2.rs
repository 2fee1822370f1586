//! Table 2 by measurement (shortened to 4 configurations), and the command's JSON.

use remote_site::lockstep::default_slave;
use remote_site::table2::{run, Options};
use remote_site::ControllerKind;

#[test]
fn table2_reproduces_the_reports_ranking() {
    let rows = run(
        &default_slave(),
        &Options {
            configurations: 4,
            seed: 2,
        },
        |_| {},
    );
    let get = |k: ControllerKind| rows.iter().find(|(kind, _)| *kind == k).unwrap().1.clone();
    let (pp, hy, st, im, ro) = (
        get(ControllerKind::PositionPosition),
        get(ControllerKind::Hybrid),
        get(ControllerKind::Stiffness),
        get(ControllerKind::Impedance),
        get(ControllerKind::Roic),
    );
    // Constant stiffness: stiffness, impedance, ROIC yes; the joint-space two no.
    for r in [&st, &im, &ro] {
        assert!(r.stiffness_cv < 0.05, "{r:?}");
    }
    for r in [&pp, &hy] {
        assert!(r.stiffness_cv > 0.2, "{r:?}");
    }
    // Decoupled transient: only impedance.
    assert!(im.coupling < 0.05, "{im:?}");
    for r in [&pp, &hy, &st] {
        assert!(r.coupling > 4.0 * im.coupling, "{r:?}");
    }
    // Mean eigenvalue constant only for impedance.
    assert!(im.mean_eigenvalue_spread < 1e-3);
    assert!(st.mean_eigenvalue_spread > 0.05 && pp.mean_eigenvalue_spread > 0.05);
    // Global stability of the globally stable ones.
    assert!(
        pp.converged && st.converged && im.converged,
        "{pp:?} {st:?} {im:?}"
    );
}

#[test]
fn table2_command_writes_json_with_exactly_the_fields() {
    let path = std::env::temp_dir().join(format!("table2-{}.json", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_remote-site"))
        .args(["table2", "--configs", "2", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("stiffness_cv:") && stdout.contains("tick_ns:"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let obj = v.as_object().unwrap();
    let mut keys: Vec<_> = obj.keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "hybrid",
            "impedance",
            "position_position",
            "roic",
            "stiffness"
        ]
    );
    for row in obj.values() {
        let mut fields: Vec<_> = row.as_object().unwrap().keys().cloned().collect();
        fields.sort();
        assert_eq!(
            fields,
            [
                "converged",
                "coupling",
                "mean_eigenvalue_spread",
                "settle_s",
                "stiffness_cv",
                "tick_ns"
            ]
        );
    }
    let _ = std::fs::remove_file(path);
}
