//! What a user sees of a command besides its files: log lines, `-q`, the
//! provenance written beside the numbers, completions and manual pages.

use crate::util::*;

/// A log line: `[RFC 3339 UTC time, elapsed seconds] message`.
fn is_log_line(line: &str) -> bool {
    let Some(rest) = line.strip_prefix('[') else {
        return false;
    };
    let Some((stamp, _)) = rest.split_once("] ") else {
        return false;
    };
    let Some((time, secs)) = stamp.split_once(' ') else {
        return false;
    };
    let b = time.as_bytes();
    time.len() == 20
        && b[4] == b'-'
        && b[10] == b'T'
        && b[19] == b'Z'
        && humantime::parse_rfc3339(time).is_ok()
        && secs
            .trim()
            .strip_suffix('s')
            .is_some_and(|s| s.parse::<f64>().is_ok())
}

#[test]
fn logs_carry_the_wall_clock_and_quiet_keeps_only_results() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, table, log) = run(&["run", "-o", p(&out), "--levels", "6"]);
    assert_eq!(code, 0, "{log}");
    assert!(!log.is_empty());
    for line in log.lines() {
        assert!(is_log_line(line), "not a log line: {line:?}");
    }
    assert!(
        table.contains("roughness") && table.contains("in mm"),
        "{table}"
    );

    // -q: the same results on standard output, nothing on standard error.
    let store = out.join("store");
    for args in [
        vec!["-q", "bands", p(&store), "-o", p(&dir.path().join("b"))],
        vec!["-q", "info", p(&store)],
        vec!["-q", "verify", p(&store)],
    ] {
        let (code, stdout, stderr) = run(&args);
        assert_eq!(code, 0, "{args:?}: {stderr}");
        assert!(stderr.is_empty(), "{args:?}: {stderr}");
        assert!(!stdout.is_empty(), "{args:?}: no result on stdout");
    }
}

#[test]
fn summary_and_band_files_say_what_made_them() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("m.ply");
    let (code, _, err) = run(&["-q", "synth", "saddle", "--grid", "40", "-o", p(&mesh)]);
    assert_eq!(code, 0, "{err}");
    let out = dir.path().join("out");
    let args = [
        "-q",
        "run",
        p(&mesh),
        "-o",
        p(&out),
        "--units",
        "mm",
        "--scheme",
        "gaussian",
        "--cutoffs",
        "0.25,0.8",
        "--band",
        "r=..0.25mm",
        "--band",
        "rest=250um..",
    ];
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["format"], "meshbands-summary/2");
    assert_eq!(s["units"], "mm");
    let pv = &s["provenance"];
    assert_eq!(pv["tool_version"], env!("CARGO_PKG_VERSION"));
    assert!(humantime::parse_rfc3339(pv["created"].as_str().unwrap()).is_ok());
    let argv: Vec<&str> = pv["command_line"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(&argv[1..], &args[..]);
    assert_eq!(pv["source"]["path"], p(&mesh));
    assert_eq!(
        pv["source"]["bytes"],
        std::fs::metadata(&mesh).unwrap().len()
    );
    assert_eq!(pv["source"]["sha256"].as_str().unwrap().len(), 64);
    assert_eq!(pv["scheme"]["name"], "gaussian");
    // In the store's unit.
    let c: Vec<f64> = pv["scheme"]["cutoffs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(c, [0.25, 0.8]);
    assert_eq!(pv["scheme"]["weights"], "cotan");
    assert_eq!(s["bands"][0]["asked"], "r=..0.25mm");
    assert_eq!(s["bands"][0]["wavelengths"]["to"], 0.25);
    assert!(s["bands"][1]["wavelengths"]["to"].is_null());
    // Every band file's header says the same.
    let ply = std::fs::read(out.join("r.ply")).unwrap();
    let header =
        String::from_utf8_lossy(&ply[..ply.windows(10).position(|w| w == b"end_header").unwrap()]);
    assert!(
        header.contains("comment band r=..0.25mm (levels 1; wavelengths below 0.25 mm)"),
        "{header}"
    );
    assert!(
        header.contains(&format!("comment source {} (", p(&mesh))),
        "{header}"
    );
    assert!(
        header.contains(pv["source"]["sha256"].as_str().unwrap()),
        "{header}"
    );
    assert!(header.contains("comment units mm"), "{header}");
    assert!(
        header.contains("comment scheme gaussian, 2 levels, cut-offs 0.25 mm, 0.8 mm"),
        "{header}"
    );
    // SOURCE_DATE_EPOCH fixes the time, for outputs made again byte for byte.
    let again = dir.path().join("again");
    let out2 = bin()
        .args(["-q", "bands", p(&out.join("store")), "-o", p(&again)])
        .env("SOURCE_DATE_EPOCH", "1700000000")
        .output()
        .unwrap();
    assert!(out2.status.success());
    let s2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(again.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s2["provenance"]["created"], "2023-11-14T22:13:20Z");
}

#[test]
fn default_bands_sum_to_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, table, err) = run(&["run", "-o", p(&out), "--levels", "8"]);
    assert_eq!(code, 0, "{err}");
    assert!(!err.contains("used by no band"), "{err}");
    assert!(table.contains("7-8+approx"), "{table}");
    // roughness + waviness + form = the input, vertex by vertex.
    let r = read_ply_table(&out.join("roughness.ply")).vec3("dx", "dy", "dz");
    let w = read_ply_table(&out.join("waviness.ply")).vec3("dx", "dy", "dz");
    let f = read_ply_table(&out.join("form.ply")).vec3("x", "y", "z");
    let input = meshbands::synth::builtin().mesh.positions;
    let worst = (0..input.len())
        .map(|i| {
            (0..3)
                .map(|k| (r[i][k] + w[i][k] + f[i][k] - input[i][k]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(worst < 1e-12, "{worst}");
}

#[test]
fn completions_and_manual_pages_come_from_the_options() {
    let (code, bash, err) = run(&["completions", "bash"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        bash.contains("_meshbands()") && bash.contains("--end-effects"),
        "{bash}"
    );
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = run(&["-q", "man", "-o", p(dir.path())]);
    assert_eq!(code, 0, "{err}");
    let main = std::fs::read_to_string(dir.path().join("meshbands.1")).unwrap();
    assert!(main.contains(".TH") && main.contains("decompose"), "{main}");
    for page in ["meshbands-run.1", "meshbands-bands.1"] {
        let text = std::fs::read_to_string(dir.path().join(page)).unwrap();
        assert!(
            text.contains(".TH") && text.contains("threads"),
            "{page}: {text}"
        );
    }
}

#[test]
fn json_on_run_and_bands_is_the_summary_document() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let (code, stdout, err) = run(&["-q", "run", "-o", p(&out), "--levels", "4", "--json"]);
    assert_eq!(code, 0, "{err}");
    let file = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let written: serde_json::Value = serde_json::from_str(&file).unwrap();
    assert_eq!(printed, written);
    let b = dir.path().join("b");
    let (code, stdout, err) = run(&["bands", p(&out.join("store")), "-o", p(&b), "--json"]);
    assert_eq!(code, 0, "{err}");
    let printed: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let file = std::fs::read_to_string(b.join("summary.json")).unwrap();
    assert_eq!(
        printed,
        serde_json::from_str::<serde_json::Value>(&file).unwrap()
    );
}

#[test]
fn import_logs_its_stages_in_bytes_then_vertices_and_quiet_shows_none() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("m.ply");
    let (code, _, err) = run(&["-q", "synth", "saddle", "--grid", "40", "-o", p(&mesh)]);
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::metadata(&mesh).unwrap().len();
    let (code, stdout, log) = run(&["import", p(&mesh), "-o", p(&dir.path().join("s"))]);
    assert_eq!(code, 0, "{log}");
    assert!(stdout.is_empty(), "{stdout}");
    for line in log.lines() {
        assert!(is_log_line(line), "not a log line: {line:?}");
    }
    // Each measured stage says its size in the user's terms, in order.
    let mut at = 0;
    for stage in [
        format!("] read: {bytes} bytes"),
        "] order: 1600 vertices".into(),
        "] neighbours: 3042 faces".into(),
        "] weights: 3042 faces".into(),
        "] operator: 1600 vertices".into(),
        "] write store".into(),
        "] imported 1600 vertices, 3042 faces".into(),
    ] {
        let found = log[at..]
            .find(&stage)
            .unwrap_or_else(|| panic!("{stage} in {log}"));
        at += found + stage.len();
    }
    let (code, stdout, stderr) = run(&["-q", "import", p(&mesh), "-o", p(&dir.path().join("q"))]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stderr.is_empty() && stdout.is_empty(), "{stderr}{stdout}");
}

/// Runs `args` with a terminal (80 columns) as standard error, through
/// util-linux `script`; `None` where it is not installed.
fn on_a_terminal(args: &[&str]) -> Option<String> {
    let command = std::iter::once(env!("CARGO_BIN_EXE_meshbands"))
        .chain(args.iter().copied())
        .map(|a| format!("'{a}'"))
        .collect::<Vec<_>>()
        .join(" ");
    let out = std::process::Command::new("script")
        .args([
            "-qec",
            &format!("stty cols 80 rows 24; {command}"),
            "/dev/null",
        ])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    Some(String::from_utf8_lossy(&out.stdout).into_owned())
}

#[test]
fn on_a_terminal_each_finished_import_stage_keeps_a_line() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("m.ply");
    let (code, _, err) = run(&["-q", "synth", "saddle", "--grid", "60", "-o", p(&mesh)]);
    assert_eq!(code, 0, "{err}");
    let Some(screen) = on_a_terminal(&["import", p(&mesh), "-o", p(&dir.path().join("s"))]) else {
        eprintln!("util-linux `script` is not runnable here; the terminal check is skipped");
        return;
    };
    // A finished stage's line ends the line: nothing drawn later (a
    // carriage return, a cursor move) can overwrite it.
    let mut at = 0;
    for (stage, what) in [
        ("read", " KiB in "),
        ("order", " 3,600 vertices in "),
        ("neighbours", " 6,962 faces in "),
        ("weights", " 6,962 faces in "),
        ("operator", " 3,600 vertices in "),
        ("rim distance", " in "),
        ("write store", " in "),
    ] {
        let start = format!("  {stage} done");
        let found = screen[at..]
            .find(&start)
            .unwrap_or_else(|| panic!("no `{start}` in {screen:?}"));
        let line = &screen[at + found..];
        let line = &line[..line.find('\n').expect("a line ends")];
        assert!(line.contains(what), "{line:?}");
        assert!(
            !line.trim_end_matches('\r').contains(['\r', '\x1b']),
            "drawn over: {line:?}"
        );
        at += found + line.len();
    }
    assert!(
        screen[at..].contains("] imported 3600 vertices"),
        "{screen:?}"
    );
}
