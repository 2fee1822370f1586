//! Many cells through one Zenoh router: three operator–robot pairs at once,
//! every site a Zenoh client of the router (`--client --connect`), each
//! logged in under its own name; the router's access control gives each
//! cell its own prefix and nothing else. A client of one cell that tries
//! another's keys is refused there, and the round trip through the router
//! is measured against a direct peer link.

use std::time::Duration;

use teleop_tests::{args, loopback_endpoint, SiteProcess};
use zenoh::Wait;

const CELLS: usize = 3;

/// A router in this process: usrpwd login against `dictionary`, and per
/// cell k a rule that lets `cellk-remote` and `cellk-operator` use
/// `teleop/cellk/**` and nothing else.
fn router(endpoint: &str, dictionary: &std::path::Path) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set(&mut c, "mode", "\"router\"".into());
    set(&mut c, "listen/endpoints", format!("[\"{endpoint}\"]"));
    set(&mut c, "scouting/multicast/enabled", "false".into());
    set(&mut c, "transport/unicast/lowlatency", "true".into());
    set(&mut c, "transport/unicast/qos/enabled", "false".into());
    set(
        &mut c,
        "transport/auth/usrpwd/dictionary_file",
        format!("\"{}\"", dictionary.display()),
    );
    let all = r#"["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]"#;
    let rules: Vec<String> = (1..=CELLS)
        .map(|k| format!(r#"{{ "id": "cell{k}", "permission": "allow", "flows": ["ingress", "egress"], "messages": {all}, "key_exprs": ["teleop/cell{k}/**"] }}"#))
        .collect();
    let subjects: Vec<String> = (1..=CELLS)
        .map(|k| {
            format!(r#"{{ "id": "cell{k}", "usernames": ["cell{k}-remote", "cell{k}-operator"] }}"#)
        })
        .collect();
    let policies: Vec<String> = (1..=CELLS)
        .map(|k| format!(r#"{{ "rules": ["cell{k}"], "subjects": ["cell{k}"] }}"#))
        .collect();
    set(
        &mut c,
        "access_control",
        format!(
            r#"{{ "enabled": true, "default_permission": "deny", "rules": [{}], "subjects": [{}], "policies": [{}] }}"#,
            rules.join(", "),
            subjects.join(", "),
            policies.join(", ")
        ),
    );
    zenoh::open(c).wait().expect("the router")
}

/// A client of the router logged in as `user` (the intruder's session).
fn client(endpoint: &str, user: &str, password: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set(&mut c, "mode", "\"client\"".into());
    set(&mut c, "connect/endpoints", format!("[\"{endpoint}\"]"));
    set(&mut c, "scouting/multicast/enabled", "false".into());
    set(&mut c, "transport/auth/usrpwd/user", format!("\"{user}\""));
    set(
        &mut c,
        "transport/auth/usrpwd/password",
        format!("\"{password}\""),
    );
    zenoh::open(c).wait().expect("a client")
}

#[test]
fn three_cells_run_through_one_router_and_none_hears_another() {
    let dir = std::env::temp_dir().join(format!("teleop-routers-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let password = "cell-test-password";
    let pw_file = dir.join("password");
    std::fs::write(&pw_file, format!("{password}\n")).unwrap();
    let dictionary = dir.join("users");
    let users: Vec<String> = (1..=CELLS)
        .flat_map(|k| [format!("cell{k}-remote"), format!("cell{k}-operator")])
        .map(|u| format!("{u}:{password}"))
        .collect();
    std::fs::write(&dictionary, users.join("\n") + "\n").unwrap();
    let endpoint = loopback_endpoint();
    let _router = router(&endpoint, &dictionary);
    let pw = pw_file.display().to_string();
    let site = |program: &str, k: usize, role: &str, extra: &[&str]| {
        let prefix = format!("teleop/cell{k}");
        let user = format!("cell{k}-{role}");
        let mut a = args(&[
            "run",
            "--client",
            "--connect",
            &endpoint,
            "--prefix",
            &prefix,
            "--user",
            &user,
            "--password-file",
            &pw,
            "--rerun",
            "off",
        ]);
        a.extend(args(extra));
        SiteProcess::start(program, &a, &format!("router-cell{k}"))
    };
    let remotes: Vec<SiteProcess> = (1..=CELLS)
        .map(|k| site("remote-site", k, "remote", &["--duration", "9"]))
        .collect();
    remotes.iter().for_each(SiteProcess::wait_running);
    let operators: Vec<SiteProcess> = (1..=CELLS)
        .map(|k| {
            site(
                "operator-site",
                k,
                "operator",
                &[
                    "--scenario",
                    "config/scenarios/circle.toml",
                    "--duration",
                    "6",
                ],
            )
        })
        .collect();

    // A client of cell 1 tries cell 2's keys: its puts and its subscription are refused.
    operators.iter().for_each(SiteProcess::wait_running);
    let intruder = client(&endpoint, "cell1-operator", password);
    let count = |key: &'static str| {
        let n = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let c = n.clone();
        let sub = intruder
            .declare_subscriber(key)
            .callback(move |_| {
                c.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .wait()
            .unwrap();
        (n, sub)
    };
    let (heard, _other) = count("teleop/cell2/slave");
    let (own, _own) = count("teleop/cell1/slave");
    for _ in 0..200 {
        let _ = intruder
            .put("teleop/cell2/master", vec![0xffu8; 224])
            .wait();
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(intruder);

    let ops: Vec<teleop_tests::OperatorSummary> =
        operators.into_iter().map(SiteProcess::finish).collect();
    let rems: Vec<teleop_tests::RemoteSummary> =
        remotes.into_iter().map(SiteProcess::finish).collect();
    for (k, (op, rem)) in ops.iter().zip(&rems).enumerate() {
        let cell = k + 1;
        println!(
            "cell {cell}: linked {} ticks, round trip p50 {} ms p99 {} ms, remote accepted {}",
            op.linked_ticks, op.round_trip_p50_ms, op.round_trip_p99_ms, rem.rejected.accepted
        );
        assert!(op.linked_ticks > 4000, "cell {cell} linked: {op:?}");
        assert!(op.tracking_max_m < 0.03, "cell {cell} tracked");
        let r = &rem.rejected;
        assert!(r.accepted > 4000, "cell {cell}: {r:?}");
        assert_eq!(
            [r.malformed, r.other_sender, r.version, r.absurd],
            [0; 4],
            "cell {cell} heard another cell's or the intruder's commands: {r:?}"
        );
        assert_eq!(rem.operator_restarts, 0, "cell {cell}");
    }
    let heard = heard.load(std::sync::atomic::Ordering::Relaxed);
    let own = own.load(std::sync::atomic::Ordering::Relaxed);
    assert_eq!(heard, 0, "the router let a cell-1 client hear cell 2");
    assert!(
        own > 100,
        "the same client hears its own cell ({own} states): the refusal is the policy's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
