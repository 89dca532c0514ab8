//! The dashboard in a real browser: a real server with `--http-listen`, a run and a real worker,
//! and headless Chromium driven through chromedriver (WebDriver). Without the token the page
//! shows only its login form and the API refuses; after logging in the runs table lists the run
//! and updates live, the run's fitness curve gains points as generations complete (on the open
//! page, from server-sent events), each run's row shows its own evaluation rate and live
//! workers, a generation lists its individuals, a genome's replay animates (the robot's drawn
//! position changes between frames), and a foraging genome's replay draws its ethogram and shows
//! the selected behaviour of the frame on screen as it plays. The browser's console has no
//! errors, no page is wider than a phone's window, and every page is saved as a screenshot at
//! laptop and phone size into `docs/dashboard/`.
//!
//! Needs `chromium` and `chromedriver` on the PATH (Debian: `apt-get install chromium
//! chromium-driver`; `.ci/run` installs them): without them the test fails and says so.

use std::{
    io::{Read, Write},
    net::TcpStream,
    os::unix::process::CommandExt,
    path::{Path, PathBuf},
    process::{Child, Command, Stdio},
    time::Duration,
};

use anyhow::{Context, Result, bail, ensure};
use evolve_tests::{
    ServerOptions, ServerProcess, TEST_TOKEN, WorkerProcess, create_run, free_port, small_run,
    wait_for,
};
use proto::v1::{Behaviour, GetStatusRequest, RunParameters};
use serde_json::{Value, json};

use crate::webdriver::Browser;

/// The window sizes every page is saved at.
const LAPTOP: (u32, u32) = (1366, 768);
const PHONE: (u32, u32) = (390, 844);
/// How long any one wait of the test may take.
const WAIT: Duration = Duration::from_secs(60);

/// Chromium's flags on a machine without a network: no first-run, sync, update or QUIC traffic
/// that would stall the start.
const CHROMIUM_FLAGS: [&str; 8] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
];

/// The absolute path of `program` on the PATH.
fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|dir| dir.join(program))
            .find(|path| path.is_file())
    })
}

/// A chromedriver process on a free loopback port, killed when dropped.
struct Chromedriver {
    child: Child,
    port: u16,
}

impl Drop for Chromedriver {
    /// Kills chromedriver's whole process group: the browser it started too, even when the test
    /// failed before it could end the session.
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.child.id()) {
            // SAFETY: kill(2) with a negative pid signals that process group; no memory is shared.
            unsafe { libc::kill(-pid, libc::SIGKILL) };
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn start_chromedriver(log: &Path) -> Result<Chromedriver> {
    let Some(driver) = on_path("chromedriver") else {
        bail!(
            "chromedriver is not on the PATH: this test drives a real browser; install it with \
             `apt-get install -y chromium chromium-driver` (.ci/run does)"
        );
    };
    let port = free_port();
    let log = std::fs::File::create(log)?;
    let child = Command::new(driver)
        .arg(format!("--port={port}"))
        // A group of its own, which Drop kills with every browser process in it.
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("start chromedriver")?;
    let driver = Chromedriver { child, port };
    wait_for("chromedriver to listen", WAIT, || async move {
        TcpStream::connect(("127.0.0.1", port)).ok().map(drop)
    })
    .await?;
    Ok(driver)
}

async fn open_browser(driver: &Chromedriver, profile: &Path) -> Result<Browser> {
    let Some(chromium) = on_path("chromium").or_else(|| on_path("chromium-browser")) else {
        bail!(
            "chromium is not on the PATH: this test drives a real browser; install it with \
             `apt-get install -y chromium chromium-driver` (.ci/run does)"
        );
    };
    let mut args: Vec<String> = CHROMIUM_FLAGS.iter().map(|s| (*s).to_owned()).collect();
    args.push(format!("--user-data-dir={}", profile.display()));
    args.push(format!("--window-size={},{}", LAPTOP.0, LAPTOP.1 + 200));
    let capabilities = json!({
        "browserName": "chrome",
        "goog:chromeOptions": { "binary": chromium, "args": args },
        "goog:loggingPrefs": { "browser": "ALL" },
    });
    Browser::open(driver.port, capabilities).context("open a chromium session through chromedriver")
}

/// The browser console's errors since the last call (entries of level SEVERE).
async fn console_errors(browser: &Browser) -> Result<Vec<String>> {
    let log = browser.browser_log()?;
    let entries = log.as_array().cloned().unwrap_or_default();
    Ok(entries
        .iter()
        .filter(|entry| entry["level"] == "SEVERE")
        .map(|entry| entry["message"].as_str().unwrap_or_default().to_owned())
        .collect())
}

async fn script(browser: &Browser, code: &str) -> Result<Value> {
    browser.execute(code)
}

/// Polls `code` in the page until it returns something other than null or false.
async fn wait_script(browser: &Browser, what: &str, code: &str) -> Result<Value> {
    wait_for(what, WAIT, || async {
        match browser.execute(code) {
            Ok(Value::Null | Value::Bool(false)) | Err(_) => None,
            Ok(value) => Some(value),
        }
    })
    .await
}

/// Saves the page at laptop and phone size as `<folder>/<name>-{laptop,phone}.png`, and
/// checks that at phone size nothing is wider than the window.
async fn screenshots(browser: &Browser, name: &str) -> Result<()> {
    // The README's screenshots (docs/dashboard) are refreshed with EVOLVE_UPDATE_SCREENSHOTS=1;
    // otherwise they go beside the build and a test run leaves the source tree as it was.
    let folder = if std::env::var_os("EVOLVE_UPDATE_SCREENSHOTS").is_some() {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/dashboard")
    } else {
        Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard")
    };
    std::fs::create_dir_all(&folder)?;
    for (size, (width, height)) in [("laptop", LAPTOP), ("phone", PHONE)] {
        set_viewport(browser, width, height).await?;
        if size == "phone" {
            let overflow = script(
                browser,
                "return document.documentElement.scrollWidth - window.innerWidth;",
            )
            .await?;
            ensure!(
                overflow.as_f64().unwrap_or(f64::MAX) <= 1.0,
                "the {name} page is {overflow} px wider than a {width} px window"
            );
            let scrolled = script(
                browser,
                "return [...document.querySelectorAll('.table-wrap')]\
                 .filter((w) => w.scrollWidth > w.clientWidth + 1).length;",
            )
            .await?;
            ensure!(
                scrolled == json!(0),
                "{scrolled} tables of the {name} page scroll sideways at {width} px"
            );
        }
        let png = browser.screenshot()?;
        std::fs::write(folder.join(format!("{name}-{size}.png")), png)?;
    }
    set_viewport(browser, LAPTOP.0, LAPTOP.1).await?;
    Ok(())
}

/// Makes the page's viewport `width` × `height` CSS pixels (at one device pixel each), as a
/// phone's when `mobile` (Chromium's device emulation: windows have a minimum width, phones do
/// not).
async fn set_viewport(browser: &Browser, width: u32, height: u32) -> Result<()> {
    let mobile = width < 600;
    browser.devtools(
        "Emulation.setDeviceMetricsOverride",
        json!({
            "width": width, "height": height, "deviceScaleFactor": 1, "mobile": mobile,
        }),
    )?;
    tokio::time::sleep(Duration::from_millis(400)).await;
    let inner = script(browser, "return [window.innerWidth, window.innerHeight];").await?;
    ensure!(
        inner == json!([width, height]),
        "the viewport is {inner}, not {width} × {height}"
    );
    Ok(())
}

/// A plain HTTP/1.1 request to the dashboard: the status code and the body.
fn http(
    port: u16,
    method: &str,
    path: &str,
    headers: &[&str],
    body: &str,
) -> Result<(u16, String)> {
    let mut stream = TcpStream::connect(("127.0.0.1", port))?;
    stream.set_read_timeout(Some(Duration::from_secs(10)))?;
    let mut request =
        format!("{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n");
    for header in headers {
        request.push_str(header);
        request.push_str("\r\n");
    }
    request.push_str(&format!("Content-Length: {}\r\n\r\n{body}", body.len()));
    stream.write_all(request.as_bytes())?;
    let mut response = String::new();
    stream.read_to_string(&mut response)?;
    let code = response
        .split_whitespace()
        .nth(1)
        .and_then(|code| code.parse().ok())
        .with_context(|| format!("not an HTTP response: {response:?}"))?;
    Ok((code, response))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_in_a_real_browser() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let http_port = free_port();
    let server = ServerProcess::start(
        dir.path(),
        ServerOptions {
            extra_args: vec!["--http-listen".to_owned(), format!("127.0.0.1:{http_port}")],
            ..ServerOptions::default()
        },
    )
    .await?;
    let mut users = server.user_client().await?;
    // A tiny foraging stage for a foraging genome's replay: one generation of everything it
    // takes its behaviours from, then one of four salience genomes in 20 s trials.
    let mut inputs = Vec::new();
    for (name, parameters) in [
        (
            "input-wall-seek",
            small_run(Behaviour::WallSeek, 4, 1, 1, 100, 5),
        ),
        (
            "input-corner-seek",
            small_run(Behaviour::CornerSeek, 4, 1, 1, 100, 6),
        ),
        (
            "input-cylinder-seek",
            small_run(Behaviour::CylinderSeek, 1, 1, 1, 100, 3),
        ),
    ] {
        inputs.push(create_run(&mut users, name, parameters).await?.run_id);
    }
    let foraging = create_run(
        &mut users,
        "dashboard-foraging",
        RunParameters {
            behaviour: Behaviour::Salience as i32,
            population: 4,
            generations: 1,
            trials_per_genome: 1,
            seed: FORAGING_SEED,
            foraging_duration_seconds: 20.0,
            ..RunParameters::default()
        },
    )
    .await?;
    let run = create_run(
        &mut users,
        "dashboard-wall-seek",
        small_run(Behaviour::WallSeek, 8, 1000, 1, 1500, 16),
    )
    .await?;
    let run_id = run.run_id;

    // Without the token the API answers nothing; with it, it does.
    let (code, _) = http(http_port, "GET", "/api/status", &[], "")?;
    assert_eq!(code, 401, "/api/status without a token");
    let (code, body) = http(
        http_port,
        "GET",
        "/api/events",
        &["Cookie: evolve_session=guess"],
        "",
    )?;
    assert_eq!(code, 401, "/api/events with a made-up session: {body}");
    let bearer = format!("Authorization: Bearer {TEST_TOKEN}");
    let (code, body) = http(http_port, "GET", "/api/status", &[&bearer], "")?;
    assert_eq!(code, 200, "/api/status with the token: {body}");
    assert!(body.contains("dashboard-wall-seek"), "{body}");
    let (code, body) = http(
        http_port,
        "POST",
        "/login",
        &["Content-Type: application/x-www-form-urlencoded"],
        "token=wrong",
    )?;
    assert_eq!(code, 303, "{body}");
    assert!(
        !body.to_lowercase().contains("set-cookie"),
        "a wrong token got a cookie: {body}"
    );

    let driver = start_chromedriver(&dir.path().join("chromedriver.log")).await?;
    let browser = open_browser(&driver, &dir.path().join("chromium-profile")).await?;
    let runs = Runs {
        main: run_id,
        foraging: foraging.run_id,
        cylinder: inputs[2],
    };
    let outcome = drive(&browser, &server, http_port, runs).await;
    let errors = console_errors(&browser).await;
    let _ = browser.close();
    outcome?;
    let errors = errors?;
    assert!(
        errors.is_empty(),
        "the browser console has errors: {errors:#?}"
    );
    Ok(())
}

/// The seed of the foraging run: one of its genomes' trials switches behaviour (a fixed seed
/// gives the same genomes and trials every time).
const FORAGING_SEED: u64 = 7;

/// The runs the test looks at.
#[derive(Clone, Copy, Debug)]
struct Runs {
    /// The wall-seek run watched live (more generations than the test waits for).
    main: i64,
    /// The one-generation salience run whose genome's replay shows the ethogram.
    foraging: i64,
    /// The trained cylinder-seek run: no jobs, so never any activity.
    cylinder: i64,
}

async fn drive(
    browser: &Browser,
    server: &ServerProcess,
    http_port: u16,
    runs: Runs,
) -> Result<()> {
    let run_id = runs.main;
    let base = format!("http://127.0.0.1:{http_port}/");

    // Without the token: the login form and nothing else.
    browser.goto(&base)?;
    browser.wait_for("#login", WAIT).await?;
    let shown = script(browser, "return document.getElementById('main').innerText;").await?;
    let shown = shown.as_str().unwrap_or_default();
    assert!(
        !shown.contains("dashboard-wall-seek"),
        "shown without the token: {shown}"
    );
    assert_eq!(
        script(
            browser,
            "return document.querySelectorAll('#runs, #curve, #arena').length;"
        )
        .await?,
        json!(0)
    );
    screenshots(browser, "login").await?;
    let mut errors = console_errors(browser).await?;

    // A wrong token: still nothing, and it says so.
    browser.find("#token")?.send_keys("not-the-token")?;
    browser.click("#login button")?;
    wait_script(
        browser,
        "the wrong-token notice",
        "const d = document.getElementById('denied'); return d && !d.hidden;",
    )
    .await?;
    assert_eq!(
        script(browser, "return document.querySelectorAll('#runs').length;").await?,
        json!(0)
    );

    // The token: the runs table lists the run.
    browser.find("#token")?.send_keys(TEST_TOKEN)?;
    browser.click("#login button")?;
    let row = format!("#runs tr[data-run-id='{run_id}']");
    let text = wait_script(
        browser,
        "the run in the runs table",
        &format!("const r = document.querySelector(\"{row}\"); return r && r.innerText;"),
    )
    .await?;
    let text = text.as_str().unwrap_or_default().to_owned();
    assert!(
        text.contains("dashboard-wall-seek") && text.contains("wall-seek"),
        "{text}"
    );
    assert!(text.contains("0 / 1000"), "no generation done yet: {text}");
    wait_script(
        browser,
        "the live feed",
        "return document.getElementById('live').classList.contains('on');",
    )
    .await?;

    // The worker starts; the table follows without a reload.
    script(browser, "window.stillTheSamePage = true; return true;").await?;
    let worker = WorkerProcess::start(server, 1, server.db_path.with_file_name("worker.log"))?;
    wait_script(
        browser,
        "the runs table to show a completed generation",
        &format!("const r = document.querySelector(\"{row}\"); return r && !/(^|\\s)0 \\/ 1000/.test(r.innerText) && r.innerText;"),
    )
    .await?;
    wait_script(
        browser,
        "the worker in the table",
        "return document.getElementById('worker-count').textContent === '1';",
    )
    .await?;
    assert_eq!(
        script(browser, "return window.stillTheSamePage === true;").await?,
        json!(true)
    );
    // Each run's own activity: the watched run has the worker and a rate, the trained run (no
    // jobs) neither, in the table as in GetStatus.
    let activity = wait_script(
        browser,
        "the run's own evaluation rate and worker",
        &format!("const r = document.querySelector(\"{row}\"); return r && r.dataset.liveWorkers === '1' && Number(r.dataset.evalRate) > 0 && [r.querySelector('td.rate').textContent, r.querySelector('td.workers').textContent];"),
    )
    .await?;
    assert_eq!(activity[1], json!("1"), "{activity}");
    assert_ne!(activity[0], json!("0.0"), "{activity}");
    let idle = script(
        browser,
        &format!("const r = document.querySelector(\"#runs tr[data-run-id='{}']\"); return [r.dataset.evalRate, r.dataset.liveWorkers];", runs.cylinder),
    )
    .await?;
    assert_eq!(idle, json!(["0", "0"]), "the trained run's activity");
    let status = server
        .user_client()
        .await?
        .get_status(GetStatusRequest {})
        .await?
        .into_inner();
    let of = |id: i64| status.run_activity.iter().find(|a| a.run_id == id);
    let main = of(run_id).context("the watched run's activity in GetStatus")?;
    assert_eq!(main.live_workers, 1, "{main:?}");
    assert!(main.evaluations_per_second > 0.0, "{main:?}");
    assert!(of(runs.cylinder).is_none(), "{:?}", status.run_activity);
    // Held still (SIGSTOP) while the pages are looked at, so the run cannot end before the curve
    // has been watched growing.
    worker.pause();
    screenshots(browser, "runs").await?;

    // The run's page: the curve gains points on the open page.
    browser.click(&format!("{row} a"))?;
    let first = wait_script(browser, "the fitness curve", "const c = document.getElementById('curve'); return c && Number(c.dataset.points) >= 1 && Number(c.dataset.points);").await?;
    let first = first.as_u64().unwrap_or_default();
    script(browser, "window.stillTheSamePage = 'run'; return true;").await?;
    worker.resume();
    let later = wait_script(
        browser,
        "the fitness curve to gain points",
        &format!("const c = document.getElementById('curve'); return c && Number(c.dataset.points) >= {} && Number(c.dataset.points);", first + 2),
    )
    .await?;
    assert!(later.as_u64().unwrap_or_default() >= first + 2);
    assert_eq!(
        script(browser, "return window.stillTheSamePage === 'run';").await?,
        json!(true),
        "the page was reloaded"
    );
    let drawn = script(
        browser,
        "return document.querySelectorAll('#curve circle.point.best').length;",
    )
    .await?;
    assert_eq!(
        drawn.as_u64(),
        later.as_u64().map(|n| n.max(drawn.as_u64().unwrap_or(0)))
    );
    screenshots(browser, "run").await?;
    errors.extend(console_errors(browser).await?);

    // A generation's individuals, best first.
    browser.goto(&format!("{base}#/run/{run_id}/generation/0"))?;
    let rows = wait_script(browser, "the individuals", "const t = document.querySelectorAll('#individuals tbody tr'); return t.length > 0 && t.length;").await?;
    assert_eq!(rows, json!(8), "the population");
    screenshots(browser, "generation").await?;

    // The best genome's page: its weights and its replay, animated.
    browser.click("#individuals tbody tr a")?;
    let weights = wait_script(
        browser,
        "the weights",
        "const w = document.querySelectorAll('#weights > div'); return w.length > 0 && w.length;",
    )
    .await?;
    assert_eq!(weights, json!(40));
    wait_script(
        browser,
        "the replay to start",
        "const c = document.getElementById('arena'); return c && c.dataset.frame !== undefined;",
    )
    .await?;
    let before = script(browser, "const c = document.getElementById('arena'); return [c.dataset.robotX, c.dataset.robotY, c.toDataURL()];").await?;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let after = script(browser, "const c = document.getElementById('arena'); return [c.dataset.robotX, c.dataset.robotY, c.toDataURL()];").await?;
    assert!(
        before[0] != after[0] || before[1] != after[1],
        "the robot was drawn at the same place 1.5 s apart: {} {}",
        before[0],
        before[1]
    );
    assert_ne!(
        before[2], after[2],
        "the arena's pixels did not change between frames"
    );
    let ir = script(
        browser,
        "return document.querySelectorAll('#irbars > div').length;",
    )
    .await?;
    assert_eq!(ir, json!(8), "the IR readings");
    // The replay is the stored trial run again: with one trial per genome, its fitness is the
    // genome's stored fitness to the bit.
    let hash = script(browser, "return location.hash;").await?;
    let genome_id = hash
        .as_str()
        .unwrap_or_default()
        .rsplit('/')
        .next()
        .unwrap_or_default()
        .to_owned();
    let bearer = format!("Authorization: Bearer {TEST_TOKEN}");
    let json_body = |path: String| -> Result<Value> {
        let (code, response) = http(http_port, "GET", &path, &[&bearer], "")?;
        ensure!(code == 200, "{path}: {response}");
        let body = response.split_once("\r\n\r\n").map_or("", |(_, body)| body);
        Ok(serde_json::from_str(body)?)
    };
    let genome = json_body(format!("/api/runs/{run_id}/genomes/{genome_id}"))?;
    let trace = json_body(format!(
        "/api/runs/{run_id}/genomes/{genome_id}/replay?trial=0"
    ))?;
    assert_eq!(trace["format"], json!("evolve-replay/1"));
    assert_eq!(
        trace["fitness"].as_f64().map(f64::to_bits),
        genome["genome"]["fitness"].as_f64().map(f64::to_bits),
        "the replay's fitness is the stored one"
    );
    screenshots(browser, "genome").await?;
    errors.extend(console_errors(browser).await?);

    foraging_replay(browser, server, http_port, runs.foraging).await?;
    errors.extend(console_errors(browser).await?);
    drop(worker);
    ensure!(
        errors.is_empty(),
        "the browser console has errors: {errors:#?}"
    );
    Ok(())
}

/// A foraging genome's page: its replay draws the ethogram (each behaviour's row painted
/// where the trace selects it) and, as it plays, says which behaviour the frame on screen
/// selects; scrubbed to frames of two behaviours, it names each.
async fn foraging_replay(
    browser: &Browser,
    server: &ServerProcess,
    http_port: u16,
    run_id: i64,
) -> Result<()> {
    evolve_tests::wait_finished(&server.client_config(), run_id, WAIT).await?;
    let bearer = format!("Authorization: Bearer {TEST_TOKEN}");
    let json_body = |path: String| -> Result<Value> {
        let (code, response) = http(http_port, "GET", &path, &[&bearer], "")?;
        ensure!(code == 200, "{path}: {response}");
        let body = response.split_once("\r\n\r\n").map_or("", |(_, body)| body);
        Ok(serde_json::from_str(body)?)
    };
    // The first individual (best first) whose trial switches behaviour: the seed fixes which.
    let generation = json_body(format!("/api/runs/{run_id}/generations/0"))?;
    let mut chosen = None;
    for genome in generation["genomes"].as_array().context("genomes")? {
        let genome_id = genome["genome_id"].as_i64().context("a genome id")?;
        let trace = json_body(format!(
            "/api/runs/{run_id}/genomes/{genome_id}/replay?trial=0"
        ))?;
        let selected: Vec<Option<u64>> = trace["frames"]
            .as_array()
            .context("frames")?
            .iter()
            .map(|f| f["selected"].as_u64())
            .collect();
        let mut behaviours: Vec<u64> = selected.iter().flatten().copied().collect();
        behaviours.sort_unstable();
        behaviours.dedup();
        if behaviours.len() >= 2 {
            chosen = Some((genome_id, trace, selected, behaviours));
            break;
        }
    }
    let Some((genome_id, trace, selected, behaviours)) = chosen else {
        bail!("no genome of seed {FORAGING_SEED}'s foraging run switches behaviour in its trial");
    };
    let channels: Vec<String> = trace["channels"]
        .as_array()
        .context("a foraging trace names its channels")?
        .iter()
        .map(|c| c.as_str().unwrap_or_default().to_owned())
        .collect();
    let name = |s: Option<u64>| s.map_or("none".to_owned(), |k| channels[k as usize].clone());
    let base = format!("http://127.0.0.1:{http_port}/");
    browser.goto(&format!("{base}#/run/{run_id}/genome/{genome_id}"))?;
    wait_script(
        browser,
        "the foraging replay to start",
        "const e = document.getElementById('ethogram'); return e && e.dataset.cursor !== undefined;",
    )
    .await?;

    // The ethogram: a behaviour's row is painted in its colour exactly when the trace selects it.
    let painted = script(
        browser,
        "const c = document.getElementById('ethogram'); const g = c.getContext('2d'); \
         const rows = state.replay.trace.channels.length; const h = c.height / rows; \
         return state.replay.trace.channels.map((_, k) => { \
           const [r, gr, b] = CHANNEL_COLOURS[k].match(/[0-9a-f]{2}/g).map((x) => parseInt(x, 16)); \
           const d = g.getImageData(0, Math.floor(k * h + 2), c.width, Math.max(1, Math.floor(h - 4))).data; \
           const near = (x, y) => Math.abs(x - y) <= 4; \
           let n = 0; for (let i = 0; i < d.length; i += 4) \
             if (d[i + 3] > 0 && near(d[i], r) && near(d[i + 1], gr) && near(d[i + 2], b)) n++; \
           return n; });",
    )
    .await?;
    for (k, channel) in channels.iter().enumerate() {
        let pixels = painted[k].as_u64().unwrap_or_default();
        let selects = behaviours.contains(&(k as u64));
        assert_eq!(
            pixels > 0,
            selects,
            "the ethogram's {channel} row has {pixels} pixels of its colour; the trace selects \
             it: {selects}"
        );
    }

    // Playing: the cursor moves along the ethogram and the indicator names the frame's behaviour.
    let sample = "const e = document.getElementById('ethogram'); const a = document.getElementById('arena'); \
                  return [Number(a.dataset.frame), document.getElementById('selected').textContent, e.dataset.cursor];";
    let mut cursors = Vec::new();
    for _ in 0..6 {
        let now = script(browser, sample).await?;
        let frame = now[0].as_u64().context("the frame on screen")? as usize;
        assert_eq!(
            now[1].as_str().unwrap_or_default(),
            name(selected[frame]),
            "the indicator at frame {frame}"
        );
        cursors.push(now[2].clone());
        tokio::time::sleep(Duration::from_millis(300)).await;
    }
    cursors.dedup();
    assert!(
        cursors.len() >= 3,
        "the ethogram's cursor moved through {cursors:?} in 1.8 s"
    );

    // Paused and scrubbed to a frame of each of two behaviours: the indicator names each, and
    // the robot is drawn in that behaviour's colour.
    browser.click("#play")?;
    let mut shown = Vec::new();
    for behaviour in &behaviours[..2] {
        let frame = selected
            .iter()
            .position(|s| *s == Some(*behaviour))
            .context("a frame of the behaviour")?;
        let now = script(
            browser,
            &format!(
                "const s = document.getElementById('scrub'); s.value = {frame}; \
                 s.dispatchEvent(new Event('input')); \
                 return [Number(document.getElementById('arena').dataset.frame), \
                 document.getElementById('selected').textContent];"
            ),
        )
        .await?;
        assert_eq!(
            now,
            json!([frame, name(Some(*behaviour))]),
            "scrubbed to {frame}"
        );
        shown.push(now[1].clone());
    }
    assert_ne!(shown[0], shown[1], "two behaviours, two names");
    browser.click("#play")?;
    screenshots(browser, "foraging").await?;
    Ok(())
}

#[test]
fn a_dashboard_open_to_the_network_needs_a_token() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let output = Command::new(evolve_tests::binary("evolve-server"))
        .args(["start", "--listen", &format!("127.0.0.1:{}", free_port())])
        .args(["--http-listen", &format!("0.0.0.0:{}", free_port())])
        .arg("--db")
        .arg(dir.path().join("evolve.db"))
        .env_remove("EVOLVE_TOKEN")
        .stdin(Stdio::null())
        .output()?;
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "started: {stderr}");
    assert!(
        stderr.contains("refusing to listen on non-loopback address 0.0.0.0"),
        "{stderr}"
    );
    assert!(
        !dir.path().join("evolve.db").exists(),
        "a refused start created the database"
    );
    Ok(())
}
