//! `meshbands batch` on this machine: manifests checked whole before any
//! entry runs, task slices, entries skipped when done and redone when their
//! input or settings change, a killed entry resumed, a lock per entry,
//! status, collect and the sbatch script.

use std::path::{Path, PathBuf};

use meshbands::synth::Surface;

use crate::util::*;

/// Three small meshes and a manifest of them in `dir`.
fn three(dir: &Path) -> PathBuf {
    for (name, grid) in [("a", 20), ("b", 24), ("c", 28)] {
        write_mesh(
            &dir.join(format!("{name}.ply")),
            &synth_mesh(Surface::Saddle, |c| c.grid = grid).mesh,
        );
    }
    let m = dir.join("m.tsv");
    std::fs::write(
        &m,
        "# three saddles\nlevels = 6\n\nname\tinput\tbands\nA\ta.ply\t\nB\tb.ply\tfine=1;rest=2-6+approx\n\tc.ply\n",
    )
    .unwrap();
    m
}

#[test]
fn a_batch_runs_every_entry_like_run_and_skips_what_is_done() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let m = three(d);
    let root = d.join("root");
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("3 done, 0 already done, 0 failed"), "{err}");
    for (name, mesh, bands) in [
        ("A", "a.ply", vec![]),
        (
            "B",
            "b.ply",
            vec!["--band", "fine=1", "--band", "rest=2-6+approx"],
        ),
        ("c", "c.ply", vec![]),
    ] {
        let local = d.join("local").join(name);
        let mesh = d.join(mesh);
        let (code, _, err) = run(&[
            &["-q", "run", p(&mesh), "-o", p(&local), "--levels", "6"][..],
            &bands,
        ]
        .concat());
        assert_eq!(code, 0, "{err}");
        assert!(
            band_bodies(&root.join(name)) == band_bodies(&local),
            "{name}"
        );
        let rec: serde_json::Value =
            serde_json::from_slice(&std::fs::read(root.join(name).join("entry.json")).unwrap())
                .unwrap();
        assert_eq!(rec["status"], "done");
        assert_eq!(
            rec["input"]["bytes"],
            std::fs::metadata(&mesh).unwrap().len()
        );
        let sha = meshbands::job::sha256_file(&mesh).unwrap();
        assert_eq!(rec["input"]["sha256"], sha.as_str());
    }

    // Again: nothing to do.
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("0 done, 3 already done"), "{err}");
    // The same bytes written again (a new mtime): still done, by the hash.
    std::fs::write(d.join("a.ply"), std::fs::read(d.join("a.ply")).unwrap()).unwrap();
    // Another mesh in b.ply, and other settings for c: those two again.
    write_mesh(
        &d.join("b.ply"),
        &synth_mesh(Surface::Saddle, |c| c.grid = 25).mesh,
    );
    let text = std::fs::read_to_string(&m)
        .unwrap()
        .replace("\tc.ply\n", "\tc.ply\tr=1-3;f=4-6+approx\n");
    std::fs::write(&m, text).unwrap();
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root), "--jobs", "1"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("2 done, 1 already done"), "{err}");
    assert!(
        err.contains("A: already done from this input with these settings"),
        "{err}"
    );
    let names: Vec<String> = files_of(&root.join("c")).into_iter().map(|f| f.0).collect();
    assert_eq!(
        names,
        ["entry.json", "entry.lock", "f.ply", "r.ply", "summary.json"]
    );
    let (code, out, _) = run(&["batch", "status", p(&m), "-o", p(&root)]);
    assert_eq!(code, 0);
    assert_eq!(out, "3 entries: 3 done, 0 failed, 0 pending, 0 running\n");
}

#[test]
fn a_bad_manifest_is_refused_naming_its_line_before_any_entry_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    three(d);
    let root = d.join("root");
    for (text, msg) in [
        ("name\tinput\nA\ta.ply\nB\tmissing.ply\n", "line 3: input"),
        (
            "name\tinput\nA\ta.ply\na\tb.ply\n",
            "line 3: entry name `a` is also line 2's",
        ),
        ("input\na.ply\nsub/a.ply\n", "is also line 2's"),
        (
            "name\tinput\tcolour\nA\ta.ply\tred\n",
            "line 1: unknown column `colour`",
        ),
        (
            "name\tinput\nA\ta.ply\textra\n",
            "line 2: 3 cells, but the header has 2 columns",
        ),
        (
            "name\tinput\tcutoffs\nA\ta.ply\t2.5ft\n",
            "line 2: cutoffs: `2.5ft` is not a length",
        ),
        (
            "name\tinput\tscheme\tstep\nA\ta.ply\tgaussian\t0.5\n",
            "line 2: --step applies to --scheme relax only",
        ),
        (
            "colour = red\nname\tinput\n",
            "line 1: unknown setting `colour`",
        ),
        ("# nothing\n", "no header line"),
        ("name\tinput\nlogs\ta.ply\n", "the batch root's own"),
    ] {
        std::fs::create_dir_all(d.join("sub")).unwrap();
        std::fs::copy(d.join("a.ply"), d.join("sub/a.ply")).unwrap();
        let m = d.join("bad.tsv");
        std::fs::write(&m, text).unwrap();
        let (code, _, err) = run(&["batch", p(&m), "-o", p(&root)]);
        assert_eq!(code, 2, "{text:?}: {err}");
        assert!(
            err.contains(&format!("{}: ", m.display())) && err.contains(msg),
            "{text:?}: {err}"
        );
        assert!(!root.exists(), "{text:?} wrote {}", root.display());
    }
    // CSV, with quotes around a cell of commas.
    let m = d.join("ok.csv");
    std::fs::write(
        &m,
        "name,input,scheme,cutoffs\nA,a.ply,gaussian,\"0.25mm,0.8mm\"\n",
    )
    .unwrap();
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root), "-q"]);
    assert_eq!(code, 0, "{err}");
    // A task beyond the manifest, by option or from the scheduler.
    let m = three(d);
    for (env, args, msg) in [
        (None, vec!["--task", "4"], "task 4 is out of range: "),
        (None, vec!["--task", "2", "--per-task", "2"], ""),
        (
            Some(("SLURM_ARRAY_TASK_ID", "0")),
            vec![],
            "SLURM_ARRAY_TASK_ID=0: batch tasks are numbered from 1",
        ),
        (Some(("SGE_TASK_ID", "7")), vec![], "task 7 is out of range"),
        (
            Some(("PBS_ARRAY_INDEX", "x")),
            vec![],
            "PBS_ARRAY_INDEX=x is not a task index",
        ),
    ] {
        let mut cmd = bin();
        cmd.args([&["batch", p(&m), "-o", p(&d.join("t")), "-q"][..], &args].concat());
        for v in [
            "SLURM_ARRAY_TASK_ID",
            "PBS_ARRAY_INDEX",
            "PBS_ARRAYID",
            "SGE_TASK_ID",
            "LSB_JOBINDEX",
        ] {
            cmd.env_remove(v);
        }
        if let Some((k, v)) = env {
            cmd.env(k, v);
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        if msg.is_empty() {
            assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
            // Task 2 of two per task: the third entry alone.
            assert!(d.join("t/c/summary.json").exists() && !d.join("t/A").exists());
        } else {
            assert_eq!(out.status.code(), Some(2), "{env:?} {args:?}: {err}");
            assert!(err.contains(msg), "{env:?} {args:?}: {err}");
        }
    }
}

#[test]
fn a_failing_entry_is_recorded_and_the_others_run_and_a_held_entry_is_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let m = three(d);
    std::fs::write(
        d.join("b.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 2\nend_header\n0 0\n",
    )
    .unwrap();
    let root = d.join("root");
    // Someone else holds c's lock.
    std::fs::create_dir_all(root.join("c")).unwrap();
    let held = std::fs::File::create(root.join("c/entry.lock")).unwrap();
    held.try_lock().unwrap();
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root)]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("1 done, 0 already done, 1 failed, 1 held by another process"),
        "{err}"
    );
    assert!(err.contains("2 of 3 entries not done: B, c"), "{err}");
    let (_, out, _) = run(&["batch", "status", p(&m), "-o", p(&root)]);
    assert!(
        out.starts_with("3 entries: 1 done, 1 failed, 0 pending, 1 running\n"),
        "{out}"
    );
    assert!(
        out.contains("failed  B (line 6): ") && out.contains("b.ply"),
        "{out}"
    );
    drop(held);
    let (_, out, _) = run(&["batch", "status", p(&m), "-o", p(&root)]);
    assert!(
        out.starts_with("3 entries: 1 done, 1 failed, 1 pending, 0 running\n"),
        "{out}"
    );
    let (code, _, err) = run(&["batch", "collect", p(&m), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(root.join("collect.csv")).unwrap();
    let head = csv.lines().next().unwrap();
    assert!(
        head.starts_with("entry,status,band,levels,units,Sa,Sq,Sp,Sv,Sz,Ssk,Sku,"),
        "{head}"
    );
    assert_eq!(
        csv.lines().filter(|l| l.starts_with("A,done,")).count(),
        3,
        "{csv}"
    );
    assert!(csv.lines().any(|l| l.starts_with("B,failed,")), "{csv}");
    assert!(csv.lines().any(|l| l.starts_with("c,pending,")), "{csv}");
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("collect.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 5);
    assert!(json[0]["Sa"].as_f64().unwrap() > 0.0, "{json}");
    // The slopes and the material ratio come after the columns before them.
    assert!(
        head.ends_with(",error,line,Sdq,Sdr,Sk,Spk,Svk,Smr1,Smr2,Smr,Smr_c,Smc,Smc_mr,Sxp,Vm,Vv,Vmp,Vmc,Vvc,Vvv"),
        "{head}"
    );
    assert!(json[0]["Sdq"].as_f64().unwrap() > 0.0, "{json}");
    assert!(json[0]["Vmp"].as_f64().unwrap() > 0.0, "{json}");
}

#[test]
fn a_killed_batch_resumes_its_entry_to_the_bytes_of_a_clean_one() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_mesh(
        &d.join("big.ply"),
        &synth_mesh(Surface::Saddle, |c| c.grid = 400).mesh,
    );
    let m = d.join("m.tsv");
    std::fs::write(&m, "input\tlevels\tstep\nbig.ply\t200\t0.5\n").unwrap();
    let clean = d.join("clean");
    let (code, _, err) = run(&["-q", "batch", p(&m), "-o", p(&clean)]);
    assert_eq!(code, 0, "{err}");
    let root = d.join("root");
    kill_decompose_at(
        &["-q", "batch", p(&m), "-o", p(&root)],
        &root.join("big/store"),
        &[60],
    );
    assert!(!root.join("big/store/levels/approx.mb").exists());
    assert!(
        !root.join("big/entry.json").exists(),
        "a killed entry has no record"
    );
    let (code, out, _) = run(&["batch", "status", p(&m), "-o", p(&root)]);
    assert_eq!(
        (code, out.as_str()),
        (0, "1 entry: 0 done, 0 failed, 1 pending, 0 running\n")
    );
    let (code, _, err) = run(&["batch", p(&m), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("big: ") && err.contains("kept (imported from the same mesh"),
        "{err}"
    );
    assert_resumed_like_clean(
        &clean.join("big/store"),
        &root.join("big/store"),
        "batch killed at level 60",
    );
    assert!(band_bodies(&clean.join("big")) == band_bodies(&root.join("big")));
}

#[test]
fn the_sbatch_script_packs_entries_within_the_array_limit_and_asks_for_the_largest_entrys_memory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    three(d);
    let mut text = String::from("name\tinput\n");
    for k in 1..=2001 {
        text += &format!("e{k}\ta.ply\n");
    }
    text += "big\tc.ply\n";
    let m = d.join("many.tsv");
    std::fs::write(&m, text).unwrap();
    let root = d.join("root");
    let (code, _, err) = run(&[
        "batch",
        "sbatch",
        p(&m),
        "-o",
        p(&root),
        "--time",
        "1:00:00",
        "--scheme",
        "gaussian",
        "--band",
        "r=..0.8mm",
    ]);
    assert_eq!(code, 0, "{err}");
    let s = std::fs::read_to_string(root.join("many.sbatch")).unwrap();
    // 2002 entries, three per task: 668 tasks.
    for want in [
        "#SBATCH --array=1-668%32",
        "#SBATCH --cpus-per-task=2",
        "#SBATCH --mem=512M",
        "#SBATCH --requeue",
        "#SBATCH --time=1:00:00",
        &format!(
            "#SBATCH --output={}/logs/%A_%a.log",
            std::path::absolute(&root).unwrap().display()
        ),
        "the largest entry, big, has about 784 vertices",
        " --per-task 3 --threads \"${SLURM_CPUS_PER_TASK:-1}\" --scheme gaussian --band r=..0.8mm\n",
    ] {
        assert!(s.contains(want), "{want}:\n{s}");
    }
    assert!(root.join("logs").is_dir());
    // What the script runs is a valid batch command.
    let line = s.lines().last().unwrap().strip_prefix("exec ").unwrap();
    assert!(
        line.starts_with(&format!("{} batch ", env!("CARGO_BIN_EXE_meshbands"))),
        "{line}"
    );
}
