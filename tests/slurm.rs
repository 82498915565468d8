//! A real SLURM array job on this machine: munged, slurmctld and slurmd for
//! one local node, from a configuration (and munge key) written to a
//! temporary directory; the script `batch sbatch` writes, submitted for a
//! manifest of real scans, a bad mesh and a store to band again; one running
//! task cancelled and requeued. Every good entry's bands must equal a plain
//! local `run` of the same mesh. Under CI (CI=true) the daemons must start;
//! elsewhere, without the packages, the test says so and checks nothing.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use meshbands::synth::Surface;
use meshbands::vocab::BoundaryPolicy;

use crate::util::*;

/// The daemons of a one-node cluster; stopped (by their pids) when dropped,
/// whatever the test did.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<(&'static str, Child)>,
}

impl Cluster {
    /// Starts munged, slurmctld and slurmd and waits for the node to be
    /// idle; the error carries the daemons' logs.
    fn start(dir: &Path) -> Result<Cluster, String> {
        std::fs::create_dir_all(dir).unwrap();
        let key = dir.join("munge.key");
        let mut next = xorshift(0x5eed);
        let bytes: Vec<u8> = (0..1024).map(|_| (next() >> 24) as u8).collect();
        std::fs::write(&key, bytes).unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o400)).unwrap();
        for d in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        let free_port = || {
            std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port()
        };
        let (ctld_port, d_port) = (free_port(), free_port());
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap();
        let host = host.trim().split('.').next().unwrap().to_string();
        let cpus = std::thread::available_parallelism().unwrap().get();
        let mem_mb = std::fs::read_to_string("/proc/meminfo")
            .unwrap()
            .lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .unwrap()
            / 1024
            / 2;
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=meshbands
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={d}/munge.socket
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/builtin
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MaxArraySize=1001
MinJobAge=3600
NodeName=mbnode NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN
PartitionName=debug Nodes=mbnode Default=YES MaxTime=INFINITE State=UP
"
            ),
        )
        .unwrap();
        let mut c = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
            daemons: Vec::new(),
        };
        let spawn =
            |name: &'static str, cmd: &mut Command| -> Result<(&'static str, Child), String> {
                let out = std::fs::File::create(dir.join(format!("{name}.out"))).unwrap();
                cmd.stdout(out.try_clone().unwrap())
                    .stderr(out)
                    .stdin(Stdio::null())
                    .spawn()
                    .map(|child| (name, child))
                    .map_err(|e| format!("cannot start {name}: {e}"))
            };
        let socket = dir.join("munge.socket");
        c.daemons.push(spawn(
            "munged",
            Command::new("munged").args([
                "-F".into(),
                "-f".into(),
                format!("--socket={}", socket.display()),
                format!("--key-file={}", key.display()),
                format!("--log-file={d}/munged.log"),
                format!("--pid-file={d}/munged.pid"),
                format!("--seed-file={d}/munged.seed"),
            ]),
        )?);
        c.wait_for("munged's socket", 20, |_| socket.exists())?;
        let conf_s = conf.display().to_string();
        c.daemons.push(spawn(
            "slurmctld",
            Command::new("slurmctld").args(["-D", "-f", &conf_s]),
        )?);
        c.daemons.push(spawn(
            "slurmd",
            Command::new("slurmd").args(["-D", "-f", &conf_s, "-N", "mbnode"]),
        )?);
        c.wait_for("the node to be idle", 60, |c| {
            c.out("sinfo", &["-h", "-o", "%T"]).trim() == "idle"
        })?;
        Ok(c)
    }

    /// A client command of this cluster.
    fn cmd(&self, prog: &str) -> Command {
        let mut cmd = Command::new(prog);
        cmd.env("SLURM_CONF", &self.conf);
        cmd
    }

    /// A client command's standard output ("" if it fails).
    fn out(&self, prog: &str, args: &[&str]) -> String {
        self.cmd(prog)
            .args(args)
            .stderr(Stdio::null())
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    }

    /// Runs a client command that must succeed.
    fn must(&self, prog: &str, args: &[&str]) -> String {
        let o = self.cmd(prog).args(args).output().unwrap();
        assert!(
            o.status.success(),
            "{prog} {args:?}: {}\n{}",
            String::from_utf8_lossy(&o.stderr),
            self.logs()
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    fn wait_for(
        &mut self,
        what: &str,
        secs: u64,
        ok: impl Fn(&Cluster) -> bool,
    ) -> Result<(), String> {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(secs) {
            if ok(self) {
                return Ok(());
            }
            let exited = self
                .daemons
                .iter_mut()
                .find_map(|(name, child)| child.try_wait().ok().flatten().map(|s| (*name, s)));
            if let Some((name, status)) = exited {
                return Err(format!(
                    "{name} exited ({status}) waiting for {what}\n{}",
                    self.logs()
                ));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        Err(format!("no {what} after {secs} s\n{}", self.logs()))
    }

    /// Every daemon log, for a failure's message.
    fn logs(&self) -> String {
        let mut s = String::new();
        for f in [
            "munged.out",
            "munged.log",
            "slurmctld.out",
            "slurmctld.log",
            "slurmd.out",
            "slurmd.log",
        ] {
            if let Ok(t) = std::fs::read_to_string(self.dir.join(f)) {
                let tail: Vec<&str> = t.lines().rev().take(40).collect();
                s += &format!("--- {f} (last lines)\n");
                for l in tail.into_iter().rev() {
                    s += l;
                    s.push('\n');
                }
            }
        }
        s
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Jobs first, so that no task outlives the daemons.
        let jobs = self.out("squeue", &["-h", "-o", "%A"]);
        for j in jobs.split_whitespace() {
            let _ = self.cmd("scancel").arg(j).status();
        }
        for (_, child) in self.daemons.iter_mut().rev() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

fn realdata_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MESHBANDS_REALDATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/realdata"));
    dir.join("bun_zipper.ply").exists().then_some(dir)
}

/// `scontrol show job` of one task: its `KEY=VALUE` words.
fn job_field(c: &Cluster, task: &str, key: &str) -> String {
    let text = c.out("scontrol", &["show", "job", task]);
    text.split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .unwrap_or("")
        .to_string()
}

#[test]
fn a_slurm_array_runs_the_batch_and_a_cancelled_requeued_task_finishes_it() {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let have = ["munged", "slurmctld", "slurmd", "sbatch"].iter().all(|p| {
        Command::new("which")
            .arg(p)
            .stdout(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    });
    if !have {
        assert!(
            !ci,
            "CI=true but SLURM and munge are not installed (.ci/run installs them)"
        );
        eprintln!("slurm: munged, slurmctld, slurmd or sbatch not installed; not checked");
        return;
    }
    let root_user = std::fs::read_to_string("/proc/self/status")
        .unwrap()
        .lines()
        .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"));
    if !root_user {
        assert!(
            !ci,
            "CI=true but not root: the local cluster's daemons run as root"
        );
        eprintln!("slurm: not root; not checked");
        return;
    }
    // The scans are not part of the repository: where a checkout has none
    // beside it, this test says so and passes over them, as the other
    // tests of real scans do.
    let Some(data) = realdata_dir() else {
        eprintln!("slurm: no real scans (MESHBANDS_REALDATA or ../shared/realdata); not checked");
        return;
    };
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let cluster = Cluster::start(&d.join("cluster")).unwrap_or_else(|e| panic!("{e}"));

    // The entries: real scans, a bad mesh, and a store to band again.
    std::fs::write(
        d.join("broken.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 3\n",
    )
    .unwrap();
    let mesh = synth_mesh(Surface::Saddle, |c| c.grid = 60).mesh;
    let store = import_into(d, "saddle", &mesh, BoundaryPolicy::Fixed);
    decompose_store(&store, 8, 1, 8192);
    let r = |f: &str| data.join(f).display().to_string();
    let entries: Vec<(&str, String, Vec<&str>)> = vec![
        // (name, input, the options of `run` the columns give)
        (
            "land",
            r("sample-land_mesh.ply"),
            vec!["--units", "m", "--levels", "48"],
        ),
        ("bunny", r("bun_zipper.ply"), vec!["--levels", "16"]),
        (
            "range",
            r("bun000_rangemesh.ply"),
            vec![
                "--units",
                "m",
                "--scheme",
                "gaussian",
                "--cutoffs",
                "8mm,25mm",
                "--band",
                "r=..8mm",
                "--band",
                "w=8mm..25mm",
                "--band",
                "f=25mm..",
            ],
        ),
        ("cgal", r("cgal_bunny00.off"), vec!["--levels", "8"]),
        ("nefertiti", r("nefertiti.obj"), vec!["--levels", "8"]),
        ("broken", d.join("broken.ply").display().to_string(), vec![]),
        (
            "old",
            store.display().to_string(),
            vec!["--band", "fine=1", "--band", "rest=2-8+approx"],
        ),
    ];
    let mut manifest =
        String::from("# real scans, a broken mesh, a store\nend_effects = exclude\n");
    manifest += "name\tinput\tunits\tlevels\tscheme\tcutoffs\tbands\n";
    for (name, input, opts) in &entries {
        let get = |k: &str| {
            opts.iter()
                .position(|o| *o == k)
                .map_or(String::new(), |i| opts[i + 1].to_string())
        };
        let bands: Vec<&str> = opts
            .iter()
            .enumerate()
            .filter(|(i, o)| **o == "--band" && *i + 1 < opts.len())
            .map(|(i, _)| opts[i + 1])
            .collect();
        manifest += &format!(
            "{name}\t{input}\t{}\t{}\t{}\t{}\t{}\n",
            get("--units"),
            get("--levels"),
            get("--scheme"),
            get("--cutoffs"),
            bands.join(";")
        );
    }
    let mpath = d.join("scans.tsv");
    std::fs::write(&mpath, manifest).unwrap();
    let root = d.join("out");

    // The script, as a user would submit it.
    let (code, _, err) = run(&[
        "batch",
        "sbatch",
        p(&mpath),
        "-o",
        p(&root),
        "--max-running",
        "2",
        "--cpus-per-task",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    let script = root.join("scans.sbatch");
    let text = std::fs::read_to_string(&script).unwrap();
    for want in [
        "#SBATCH --array=1-7%2",
        "#SBATCH --requeue",
        "#SBATCH --mem=",
        "#SBATCH --cpus-per-task=1",
    ] {
        assert!(text.contains(want), "{want}:\n{text}");
    }
    let job = cluster.must("sbatch", &["--parsable", p(&script)]);
    let job = job.trim().split(';').next().unwrap().to_string();
    let first = format!("{job}_1");

    // Cancel task 1 (the largest scan) while it decomposes, then requeue it.
    let levels = root.join("land/store/levels");
    let t = Instant::now();
    while !(levels.join("detail-0002.mbl").exists()
        && cluster
            .out("squeue", &["-h", "-j", &first, "-o", "%T"])
            .trim()
            == "RUNNING")
    {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "task 1 never ran:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    cluster.must("scancel", &[&first]);
    let t = Instant::now();
    while !matches!(
        job_field(&cluster, &first, "JobState").as_str(),
        "CANCELLED" | "COMPLETED" | "FAILED"
    ) {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "task 1 not cancelled:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(job_field(&cluster, &first, "JobState"), "CANCELLED");
    cluster.must("scontrol", &["requeue", &first]);
    // A requeued job waits two minutes before it is eligible; not here.
    cluster.must(
        "scontrol",
        &["update", &format!("JobId={first}"), "StartTime=now"],
    );

    let t = Instant::now();
    while !cluster
        .out("squeue", &["-h", "-j", &job, "-o", "%i"])
        .trim()
        .is_empty()
    {
        assert!(
            t.elapsed() < Duration::from_secs(240),
            "the array did not finish:\n{}",
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let log = |task: usize| {
        std::fs::read_to_string(root.join("logs").join(format!("{job}_{task}.log")))
            .unwrap_or_default()
    };
    assert_eq!(
        job_field(&cluster, &first, "JobState"),
        "COMPLETED",
        "{}",
        log(1)
    );
    assert_eq!(job_field(&cluster, &first, "Restarts"), "1", "{}", log(1));
    assert!(
        log(1).contains("interrupted") && log(1).contains("land: done"),
        "{}",
        log(1)
    );
    for task in 1..=7 {
        let want = if task == 6 { "FAILED" } else { "COMPLETED" };
        let task_id = format!("{job}_{task}");
        assert_eq!(
            job_field(&cluster, &task_id, "JobState"),
            want,
            "task {task}:\n{}",
            log(task)
        );
    }

    // Every good entry's bands are those of a plain local run.
    for (name, input, opts) in &entries {
        if *name == "broken" {
            continue;
        }
        let local = d.join("local").join(name);
        let (code, _, err) = if *name == "old" {
            run(&[&["-q", "bands", input.as_str(), "-o", p(&local)][..], opts].concat())
        } else {
            run(&[&["-q", "run", input.as_str(), "-o", p(&local)][..], opts].concat())
        };
        assert_eq!(code, 0, "{name}: {err}");
        let (a, b) = (band_bodies(&root.join(name)), band_bodies(&local));
        assert!(!a.is_empty(), "{name}: no bands");
        assert_eq!(
            a.iter().map(|f| &f.0).collect::<Vec<_>>(),
            b.iter().map(|f| &f.0).collect::<Vec<_>>(),
            "{name}"
        );
        assert!(
            a == b,
            "{name}: the batch's bands differ from a local run's"
        );
    }

    // The broken mesh is reported with its error; collect has every row.
    let (code, status, err) = run(&["batch", "status", p(&mpath), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        status.starts_with("7 entries: 6 done, 1 failed, 0 pending, 0 running"),
        "{status}"
    );
    assert!(
        status.contains("failed  broken (line 9): ") && status.contains("broken.ply"),
        "{status}"
    );
    let (code, _, err) = run(&["batch", "collect", p(&mpath), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(root.join("collect.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let bands_of = |n: &str| {
        rows.iter()
            .filter(|r| r.starts_with(&format!("{n},done,")))
            .count()
    };
    for (name, want) in [
        ("land", 3),
        ("bunny", 3),
        ("range", 3),
        ("cgal", 3),
        ("nefertiti", 3),
        ("old", 2),
    ] {
        assert_eq!(bands_of(name), want, "{name}:\n{csv}");
    }
    assert!(
        rows.iter().any(|r| r.starts_with("broken,failed,")),
        "{csv}"
    );
    assert_eq!(rows.len(), 18, "{csv}");
    drop(cluster);
    eprintln!(
        "slurm: array of 7 tasks, one cancelled and requeued, in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}
