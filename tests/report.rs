//! Pictures and the report as a person would look at them: `run --png
//! --report` opened in headless Chromium (driven over its DevTools pipe),
//! every image loaded, the parameter table holding summary.json's numbers,
//! no console error, a screenshot and a PDF print (kept in
//! target/tmp/report/); `batch collect`'s page of a fleet likewise, against
//! collect.json; and the numbers the pictures and the spectrum show are
//! those `bands` computes.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use serde_json::{Value, json};

use crate::util::{p, run};

/// A textured saddle decomposed, banded, pictured and reported by the
/// binary, in `dir/out`.
fn run_report(dir: &Path) -> PathBuf {
    let mesh = dir.join("saddle.ply");
    let (code, _, stderr) = run(&["-q", "synth", "saddle", "--grid", "41", "-o", p(&mesh)]);
    assert_eq!(code, 0, "{stderr}");
    let out = dir.join("out");
    let args = [
        "-q",
        "run",
        p(&mesh),
        "-o",
        p(&out),
        "--levels",
        "8",
        "--band",
        "roughness=1-2",
        "--band",
        "waviness=3-6",
        "--band",
        "form=approx",
        "--png",
        "--report",
        "--image-width",
        "640",
    ];
    let (code, _, stderr) = run(&args);
    assert_eq!(code, 0, "{stderr}");
    out
}

/// The browser to drive: `MESHBANDS_CHROMIUM`, or `chromium` on the PATH.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MESHBANDS_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .flat_map(|d| ["chromium", "chromium-browser"].map(|n| d.join(n)))
            .find(|p| p.is_file())
    })
}

/// The browser for `test`; without one, says so and gives `None`
/// (under CI, where .ci/run installs it, a missing one fails the test).
fn chromium_for(test: &str) -> Option<PathBuf> {
    let exe = chromium();
    if exe.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "chromium is missing: CI must install it (.ci/run)"
        );
        eprintln!("{test}: no chromium on the PATH (apt-get install chromium); not run");
    }
    exe
}

/// Chromium with its DevTools protocol on two named pipes (fd 3 in, fd 4
/// out, NUL-separated JSON), which bash's redirections hand it.
struct Browser {
    child: Child,
    to: std::fs::File,
    from: mpsc::Receiver<Value>,
    next_id: u64,
    /// Events that arrived while waiting for answers.
    events: Vec<Value>,
}

impl Browser {
    fn start(exe: &Path, dir: &Path) -> Browser {
        let (fifo_in, fifo_out) = (dir.join("cdp-in"), dir.join("cdp-out"));
        for f in [&fifo_in, &fifo_out] {
            let ok = Command::new("mkfifo").arg(f).status().expect("mkfifo runs");
            assert!(ok.success(), "mkfifo {}", f.display());
        }
        let profile = dir.join("chromium-profile");
        let child = Command::new("bash")
            .arg("-c")
            .arg(r#"exec "$BROWSER" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking --disable-component-update --disable-sync --user-data-dir="$PROFILE" --remote-debugging-pipe 3<"$FIFO_IN" 4>"$FIFO_OUT""#)
            .env("BROWSER", exe)
            .env("PROFILE", &profile)
            .env("FIFO_IN", &fifo_in)
            .env("FIFO_OUT", &fifo_out)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(dir.join("chromium.out")).unwrap())
            .stderr(std::fs::File::create(dir.join("chromium.err")).unwrap())
            .spawn()
            .expect("bash runs");
        // The order bash opens them in: fd 3 (its reading end) first.
        let to = std::fs::OpenOptions::new()
            .write(true)
            .open(&fifo_in)
            .unwrap();
        let from_file = std::fs::File::open(&fifo_out).unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(from_file);
            loop {
                let mut msg = Vec::new();
                match r.read_until(0, &mut msg) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {
                        msg.pop_if(|b| *b == 0);
                        if let Ok(v) = serde_json::from_slice::<Value>(&msg)
                            && tx.send(v).is_err()
                        {
                            break;
                        }
                    }
                }
            }
        });
        Browser {
            child,
            to,
            from: rx,
            next_id: 1,
            events: Vec::new(),
        }
    }

    fn next(&mut self) -> Value {
        self.from
            .recv_timeout(Duration::from_secs(60))
            .expect("chromium answers within a minute")
    }

    /// Sends a command (to the page's `session`, if given) and returns its
    /// result, keeping the events that come before it.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap();
        self.to.flush().unwrap();
        loop {
            let v = self.next();
            if v["id"] == json!(id) {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
            self.events.push(v);
        }
    }

    /// Waits for the event `method`.
    fn wait_for(&mut self, method: &str) {
        if self.events.iter().any(|e| e["method"] == json!(method)) {
            return;
        }
        loop {
            let v = self.next();
            let done = v["method"] == json!(method);
            self.events.push(v);
            if done {
                return;
            }
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn base64(s: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for v in s.bytes().filter_map(value) {
        acc = (acc << 6) | v as u32;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

fn png_size(png: &[u8]) -> (u32, u32) {
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG");
    let be = |i: usize| u32::from_be_bytes(png[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

/// What a page looked like in the browser.
struct Seen {
    /// What the probe returned.
    page: Value,
    /// A screenshot of the whole page, and the page printed to PDF.
    png: Vec<u8>,
    pdf: Vec<u8>,
    /// Console messages and page errors of level error.
    errors: Vec<Value>,
}

/// Opens `page` in headless Chromium at 1100 px wide, evaluates `probe`
/// (an expression giving a JSON string) once it has loaded, and takes a
/// screenshot and a PDF print of it.
fn look_at(exe: &Path, dir: &Path, page: &Path, probe: &str) -> Seen {
    let mut b = Browser::start(exe, dir);
    let target = b.call(None, "Target.createTarget", json!({"url": "about:blank"}));
    let attached = b.call(
        None,
        "Target.attachToTarget",
        json!({"targetId": target["targetId"], "flatten": true}),
    );
    let session = attached["sessionId"].as_str().unwrap().to_string();
    let s = Some(session.as_str());
    for domain in ["Page.enable", "Runtime.enable", "Log.enable"] {
        b.call(s, domain, json!({}));
    }
    b.call(
        s,
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1100, "height": 900, "deviceScaleFactor": 1, "mobile": false}),
    );
    let url = format!("file://{}", page.display());
    b.call(s, "Page.navigate", json!({"url": url}));
    b.wait_for("Page.loadEventFired");
    let probed = b.call(
        s,
        "Runtime.evaluate",
        json!({"expression": probe, "returnByValue": true}),
    );
    let page: Value = serde_json::from_str(probed["result"]["value"].as_str().unwrap()).unwrap();
    let metrics = b.call(s, "Page.getLayoutMetrics", json!({}));
    let (cw, ch) = (
        metrics["cssContentSize"]["width"].as_f64().unwrap(),
        metrics["cssContentSize"]["height"].as_f64().unwrap(),
    );
    let shot = b.call(
        s,
        "Page.captureScreenshot",
        json!({"format": "png", "captureBeyondViewport": true,
               "clip": {"x": 0, "y": 0, "width": cw, "height": ch, "scale": 1}}),
    );
    let png = base64(shot["data"].as_str().unwrap());
    let pdf = b.call(
        s,
        "Page.printToPDF",
        json!({"printBackground": true, "preferCSSPageSize": true}),
    );
    let pdf = base64(pdf["data"].as_str().unwrap());
    let _ = b.call(None, "Browser.close", json!({}));
    let errors = b
        .events
        .iter()
        .filter(|e| {
            let m = e["method"].as_str().unwrap_or("");
            (m == "Runtime.consoleAPICalled" && e["params"]["type"] == json!("error"))
                || m == "Runtime.exceptionThrown"
                || (m == "Log.entryAdded" && e["params"]["entry"]["level"] == json!("error"))
        })
        .cloned()
        .collect();
    Seen {
        page,
        png,
        pdf,
        errors,
    }
}

impl Seen {
    /// Writes the screenshot and the PDF, `NAME-screenshot.png` and
    /// `NAME.pdf`, to `target/tmp/report/TEST/`, which outlives the test's
    /// temporary directory, so that CI keeps them as artifacts and a
    /// person can look at them; prints where they are.
    fn keep(&self, test: &str, name: &str) {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("report")
            .join(test);
        std::fs::create_dir_all(&dir).unwrap();
        let (png, pdf) = (
            dir.join(format!("{name}-screenshot.png")),
            dir.join(format!("{name}.pdf")),
        );
        std::fs::write(&png, &self.png).unwrap();
        std::fs::write(&pdf, &self.pdf).unwrap();
        eprintln!(
            "{test} test: screenshot {} ({:?} px), PDF {} ({} bytes)",
            png.display(),
            png_size(&self.png),
            pdf.display(),
            self.pdf.len()
        );
    }
}

/// What the page holds, read in the page.
const PROBE: &str = r#"JSON.stringify({
  title: document.title,
  images: Array.from(document.images).map(i => ({src: i.getAttribute('src'), complete: i.complete, naturalWidth: i.naturalWidth, naturalHeight: i.naturalHeight})),
  parameters: Array.from(document.querySelectorAll('#parameters tr[data-band]')).map(tr => ({
    band: tr.dataset.band,
    cells: Object.fromEntries(Array.from(tr.querySelectorAll('td[data-key]')).map(td => [td.dataset.key, td.textContent]))
  })),
  provenance: Array.from(document.querySelectorAll('#provenance th[data-key]')).map(th => th.dataset.key),
  levels: document.querySelectorAll('#levels tr').length
})"#;

#[test]
fn the_report_opens_in_a_browser_with_every_picture_and_number() {
    let Some(exe) = chromium_for("report test") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = run_report(dir.path());
    let summary: Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    for f in ["roughness.png", "waviness.png", "form.png", "spectrum.png"] {
        let (w, h) = png_size(&std::fs::read(out.join(f)).unwrap());
        assert!(w >= 480 && h > 200, "{f}: {w} × {h}");
    }

    let seen = look_at(&exe, dir.path(), &out.join("report.html"), PROBE);
    seen.keep("report", "report");
    let page = &seen.page;

    // Every picture loaded: the three bands and the spectrum.
    let images = page["images"].as_array().unwrap();
    let srcs: Vec<&str> = images.iter().map(|i| i["src"].as_str().unwrap()).collect();
    for want in ["roughness.png", "waviness.png", "form.png", "spectrum.png"] {
        assert!(srcs.contains(&want), "{want} not in {srcs:?}");
    }
    for i in images {
        assert!(
            i["complete"] == json!(true) && i["naturalWidth"].as_u64().unwrap() > 0,
            "image not loaded: {i}"
        );
    }
    // The parameter table holds summary.json's numbers (to the digits it shows).
    let bands = summary["bands"].as_array().unwrap();
    let rows = page["parameters"].as_array().unwrap();
    assert_eq!(rows.len(), bands.len());
    let mut compared = 0;
    for (row, band) in rows.iter().zip(bands) {
        assert_eq!(row["band"], band["name"]);
        let cells = &row["cells"];
        assert_eq!(
            cells["edge_vertices"]
                .as_str()
                .unwrap()
                .parse::<u64>()
                .unwrap(),
            band["end_effects"]["edge_vertices"].as_u64().unwrap()
        );
        let Some(params) = band["parameters"].as_object() else {
            continue;
        };
        for key in ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku"] {
            let shown: f64 = cells[key].as_str().unwrap().parse().unwrap();
            let json = params[key].as_f64().unwrap();
            assert!(
                (shown - json).abs() <= 1e-4 * json.abs() + 5e-5,
                "{} {key}: the page shows {shown}, summary.json has {json}",
                band["name"]
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 14, "two bands with parameters");
    // Every provenance field of summary.json but the bands is on the page.
    let provenance: Vec<&str> = page["provenance"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k.as_str().unwrap())
        .collect();
    for key in summary.as_object().unwrap().keys() {
        assert!(
            key == "bands" || provenance.contains(&key.as_str()),
            "{key}"
        );
    }
    assert_eq!(page["levels"], json!(9), "a header and 8 levels");
    // No console message or page error of level error.
    assert!(seen.errors.is_empty(), "console errors: {:?}", seen.errors);
    // The screenshot is the page: wider than the pictures, taller than
    // three of them; the PDF has pages.
    let (w, h) = png_size(&seen.png);
    assert!(w >= 1000 && h > 1500, "{w} × {h}");
    assert!(seen.pdf.starts_with(b"%PDF"), "a PDF");
    if std::env::var_os("MESHBANDS_KEEP_REPORT").is_some() {
        let kept = dir.keep();
        eprintln!("report test: kept {}", kept.display());
    }
}

/// The Sq a picture's caption gives is the Sq `bands` wrote, bit for bit,
/// and the spectrum's Sq of a level is that of a band of the level alone.
#[test]
fn pictures_and_spectrum_show_the_numbers_bands_computes() {
    use meshbands::bands::spectrum::{SpectrumConfig, spectrum};
    use meshbands::bands::{BandsConfig, bands};
    use meshbands::progress::Silent;
    use meshbands::render::{RenderConfig, render};
    let dir = tempfile::tempdir().unwrap();
    let s = crate::util::synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 33);
    let store = crate::util::import_into(
        dir.path(),
        "s",
        &s.mesh,
        meshbands::vocab::BoundaryPolicy::Fixed,
    );
    crate::util::decompose_store(&store, 6, 2, 1000);
    let specs: Vec<String> = ["r=1-2", "w=3-4", "one=5", "f=approx"]
        .map(String::from)
        .to_vec();
    let out = dir.path().join("out");
    let summary = bands(
        &store,
        &out,
        &BandsConfig {
            bands: specs.clone(),
            ..Default::default()
        },
        &Silent,
    )
    .unwrap();
    let images = render(
        &store,
        &out,
        &RenderConfig {
            bands: specs.clone(),
            width: 500,
            ..Default::default()
        },
        &Silent,
    )
    .unwrap();
    assert_eq!(images.len(), 4);
    for (im, b) in images.iter().zip(&summary.bands) {
        assert_eq!(im.band, b.name);
        assert_eq!(
            im.sq.map(f64::to_bits),
            b.parameters.map(|p| p.sq.to_bits()),
            "{}",
            b.name
        );
        assert!(im.limit > 0.0 && out.join(&im.file).is_file());
    }
    let sp = spectrum(
        &store,
        &out,
        &SpectrumConfig {
            bands: specs,
            ..Default::default()
        },
        &Silent,
    )
    .unwrap();
    assert_eq!(sp.levels.len(), 6);
    let five = summary.bands.iter().find(|b| b.name == "one").unwrap();
    assert_eq!(sp.levels[4].parameters, five.parameters);
    assert_eq!(
        sp.levels[4].end_effects.edge_vertices,
        five.end_effects.edge_vertices
    );
    // Cut-offs grow with the level; relax's are measured.
    assert!(sp.levels.windows(2).all(|w| w[1].cutoff > w[0].cutoff));
    assert_eq!(
        sp.cutoffs_from,
        meshbands::bands::spectrum::CutoffSource::Measured
    );
}

/// `bands --per-level` prints the table and writes levels.csv,
/// levels.json and spectrum.png, and no PLY; `render` writes a picture per
/// band of a store banded earlier.
#[test]
fn per_level_writes_the_spectrum_and_no_ply() {
    let dir = tempfile::tempdir().unwrap();
    let s = crate::util::synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 25);
    let store = crate::util::import_into(
        dir.path(),
        "s",
        &s.mesh,
        meshbands::vocab::BoundaryPolicy::Fixed,
    );
    crate::util::decompose_store(&store, 5, 1, 1000);
    let out = dir.path().join("levels");
    let (code, stdout, stderr) = run(&["bands", p(&store), "-o", p(&out), "--per-level"]);
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(
        stdout
            .lines()
            .filter(|l| l
                .split_whitespace()
                .next()
                .is_some_and(|w| w.parse::<u32>().is_ok()))
            .count(),
        5,
        "{stdout}"
    );
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["levels.csv", "levels.json", "spectrum.png"]);
    let csv = std::fs::read_to_string(out.join("levels.csv")).unwrap();
    assert!(
        csv.starts_with("level,cutoff_mesh_units,rms,sa,sq,"),
        "{csv}"
    );
    assert_eq!(csv.lines().count(), 6);
    let json: Value =
        serde_json::from_slice(&std::fs::read(out.join("levels.json")).unwrap()).unwrap();
    assert_eq!(json["levels"].as_array().unwrap().len(), 5);
    assert_eq!(json["cutoffs_from"], json!("measured"));

    let pics = dir.path().join("pics");
    let (code, _, stderr) = run(&[
        "-q",
        "render",
        p(&store),
        "-o",
        p(&pics),
        "--band",
        "fine=1",
        "--view",
        "-z",
        "--image-width",
        "480",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let (w, _) = png_size(&std::fs::read(pics.join("fine.png")).unwrap());
    assert_eq!(w, 480);
    for (args, what) in [
        (&["--view", "up"][..], "view"),
        (&["--colour-range=-1"][..], "colour range"),
    ] {
        let (code, _, stderr) = run(&[&["render", p(&store), "-o", p(&pics)][..], args].concat());
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(what), "{args:?}: {stderr}");
    }
}

/// What the fleet page holds, read in the page: every image, and each
/// entry's state, head, band rows (cells by key) and error.
const FLEET_PROBE: &str = r#"JSON.stringify({
  title: document.title,
  counts: document.getElementById('counts').textContent,
  images: Array.from(document.images).map(i => ({src: i.getAttribute('src'), complete: i.complete, naturalWidth: i.naturalWidth, naturalHeight: i.naturalHeight})),
  entries: Array.from(document.querySelectorAll('#entries tbody[data-entry]')).map(tb => ({
    entry: tb.dataset.entry,
    state: tb.dataset.state,
    head: tb.querySelector('tr.entry').textContent,
    bands: Array.from(tb.querySelectorAll('tr[data-band]')).map(tr => ({
      band: tr.dataset.band,
      images: tr.querySelectorAll('img').length,
      cells: Object.fromEntries(Array.from(tr.querySelectorAll('td[data-key]')).map(td => [td.dataset.key, td.textContent]))
    })),
    error: (tb.querySelector('td[data-key=error]') || {}).textContent || null
  }))
})"#;

/// Whether `shown`, a number as the page prints it, is `value` to the
/// digits it prints: within half a unit of its last digit.
fn shows_to_its_digits(shown: &str, value: f64) -> bool {
    let Ok(v) = shown.parse::<f64>() else {
        return false;
    };
    let (mantissa, exponent) = match shown.split_once('e') {
        Some((m, e)) => (m, e.parse::<i32>().unwrap()),
        None => (shown, 0),
    };
    let decimals = mantissa.split_once('.').map_or(0, |(_, d)| d.len()) as i32;
    let half_unit = 0.5 * 10f64.powi(exponent - decimals);
    (v - value).abs() <= half_unit * (1.0 + 1e-9)
}

#[test]
fn the_fleet_page_shows_every_entry_with_its_numbers_and_pictures() {
    let Some(exe) = chromium_for("fleet page test") else {
        return;
    };
    use meshbands::synth::Surface;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Three good entries (relax on a saddle and an egg-box, gaussian with
    // wavelength bands on a plane), one bad mesh, and one added to the
    // manifest after the batch ran (pending).
    for (name, surface, grid) in [
        ("saddle", Surface::Saddle, 25),
        ("eggbox", Surface::Eggbox, 21),
        ("plane", Surface::Plane, 24),
        ("later", Surface::Saddle, 12),
    ] {
        crate::util::write_mesh(
            &d.join(format!("{name}.ply")),
            &crate::util::synth_mesh(surface, |c| c.grid = grid).mesh,
        );
    }
    std::fs::write(
        d.join("broken.ply"),
        b"ply\nformat ascii 1.0\nelement vertex 2\nend_header\n0 0\n",
    )
    .unwrap();
    let manifest = d.join("fleet.tsv");
    let lines = "name\tinput\tscheme\tlevels\tcutoffs\tbands\n\
         saddle\tsaddle.ply\t\t6\t\tr=1-2;w=3-5;f=6+approx\n\
         eggbox\teggbox.ply\t\t6\t\t\n\
         broken\tbroken.ply\t\t\t\t\n\
         plane\tplane.ply\tgaussian\t\t0.5mm,1mm\tr=..0.5mm;w=0.5mm..1mm;f=1mm..\n";
    std::fs::write(&manifest, lines).unwrap();
    let root = d.join("root");
    let (code, _, err) = run(&["batch", p(&manifest), "-o", p(&root)]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("3 done, 0 already done, 1 failed"), "{err}");
    std::fs::write(&manifest, format!("{lines}later\tlater.ply\t\t\t\t\n")).unwrap();
    let (code, _, err) = run(&["batch", "collect", p(&manifest), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("collect.html (pictures of 3 entries drawn, 0 kept, 0 without)"),
        "{err}"
    );
    // Again: the pictures of unchanged entries are kept.
    let (code, _, err) = run(&["batch", "collect", p(&manifest), "-o", p(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("(pictures of 0 entries drawn, 3 kept"),
        "{err}"
    );

    // The page is looked at where ROOT was copied as a whole.
    let copy = d.join("elsewhere");
    crate::util::copy_dir(&root, &copy);
    let seen = look_at(&exe, d, &copy.join("collect.html"), FLEET_PROBE);
    seen.keep("fleet", "collect");
    let page = &seen.page;
    assert!(seen.errors.is_empty(), "console errors: {:?}", seen.errors);
    assert!(seen.pdf.starts_with(b"%PDF"), "a PDF");
    assert_eq!(
        page["counts"],
        json!("5: 3 done, 1 failed, 1 pending, 0 running")
    );

    // Every picture loaded, one per band of a done entry, 160 px wide.
    let images = page["images"].as_array().unwrap();
    assert_eq!(images.len(), 3 + 3 + 3, "{images:?}");
    for i in images {
        assert!(
            i["complete"] == json!(true) && i["naturalWidth"] == json!(160),
            "image not loaded: {i}"
        );
        assert!(i["src"].as_str().unwrap().starts_with("thumbs/"), "{i}");
    }

    // The table holds collect.json's rows and numbers, to the digits it
    // prints.
    let json: Value =
        serde_json::from_slice(&std::fs::read(root.join("collect.json")).unwrap()).unwrap();
    let json = json.as_array().unwrap();
    let entries = page["entries"].as_array().unwrap();
    let names: Vec<&str> = entries
        .iter()
        .map(|e| e["entry"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["saddle", "eggbox", "broken", "plane", "later"]);
    let mut compared = 0;
    for e in entries {
        let name = e["entry"].as_str().unwrap();
        let rows: Vec<&Value> = json.iter().filter(|r| r["entry"] == json!(name)).collect();
        assert_eq!(e["state"], rows[0]["status"], "{name}");
        if e["state"] != json!("done") {
            assert!(e["bands"].as_array().unwrap().is_empty(), "{name}: {e}");
            assert!(
                e["head"]
                    .as_str()
                    .unwrap()
                    .contains(rows[0]["status"].as_str().unwrap())
            );
            continue;
        }
        let bands = e["bands"].as_array().unwrap();
        assert_eq!(bands.len(), rows.len(), "{name}");
        for (b, r) in bands.iter().zip(&rows) {
            assert_eq!(b["band"], r["band"], "{name}");
            assert_eq!(b["images"], json!(1), "{name} {}", b["band"]);
            let cells = &b["cells"];
            for key in ["Sa", "Sq", "Sp", "Sv", "Sz", "Ssk", "Sku"] {
                let Some(value) = r[key].as_f64() else {
                    assert!(cells.get(key).is_none(), "{name} {key}: {cells}");
                    continue;
                };
                let shown = cells[key].as_str().unwrap();
                assert!(
                    shows_to_its_digits(shown, value),
                    "{name} {} {key}: the page shows {shown}, collect.json has {value}",
                    b["band"]
                );
                compared += usize::from(key == "Sa" || key == "Sq");
            }
            assert!(shows_to_its_digits(
                cells["edge_distance"].as_str().unwrap(),
                r["edge_distance"].as_f64().unwrap()
            ));
            assert_eq!(
                cells["edge_excluded_vertices"].as_str().unwrap(),
                r["edge_excluded_vertices"].to_string()
            );
        }
        let head = e["head"].as_str().unwrap();
        assert!(head.contains(rows[0]["store"].as_str().unwrap()), "{e}");
        let unit = format!("unit {}", rows[0]["units"].as_str().unwrap());
        assert!(head.contains(&unit), "{e}");
    }
    // Sa and Sq of every band with parameters.
    let with_parameters = json.iter().filter(|r| r["Sa"].is_f64()).count();
    assert!(with_parameters >= 6, "{json:?}");
    assert_eq!(compared, 2 * with_parameters);
    // The failed entry shows its message, the pending one its state.
    let broken = entries.iter().find(|e| e["entry"] == "broken").unwrap();
    let message = json.iter().find(|r| r["entry"] == "broken").unwrap()["error"]
        .as_str()
        .unwrap();
    assert!(message.contains("broken.ply"), "{message}");
    assert_eq!(broken["error"], json!(message));
    let later = entries.iter().find(|e| e["entry"] == "later").unwrap();
    assert_eq!(later["state"], "pending");
}
