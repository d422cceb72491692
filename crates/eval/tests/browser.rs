//! The report in a real browser: `configs/ci.toml`'s report is served on
//! localhost and opened in headless Chromium, which loads every page of it
//! (the index and the pages of mistakes), checks that every image decodes
//! and every link answers, and takes a screenshot of the index.
//!
//! It needs Debian's `chromium` (`.ci/run` installs it and runs this test);
//! without it the test is ignored, not passed:
//!
//! ```sh
//! cargo test --release --workspace --test browser -- --ignored
//! ```

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The browser, as Debian installs it (or `$CHROMIUM`).
fn chromium() -> PathBuf {
    std::env::var_os("CHROMIUM").map_or_else(|| PathBuf::from("/usr/bin/chromium"), PathBuf::from)
}

/// The page the browser opens first: it loads each report page in a
/// frame, waits for it, and writes what it found into its own title.
const CHECKER: &str = r#"<!doctype html><html><head><title>running</title></head><body>
<iframe id="f" width="1200" height="900"></iframe>
<script>
async function check() {
  const pages = (await (await fetch('/__pages')).text()).split('\n').filter(p => p);
  const frame = document.getElementById('f');
  const problems = [];
  let images = 0, links = 0;
  for (const page of pages) {
    await new Promise(done => { frame.onload = done; frame.src = '/' + page; });
    const doc = frame.contentDocument;
    for (const img of doc.images) {
      if (!img.complete) await new Promise(done => { img.onload = done; img.onerror = done; });
      images += 1;
      if (img.naturalWidth === 0) problems.push(page + ': image ' + img.getAttribute('src'));
    }
    for (const a of doc.querySelectorAll('a[href]')) {
      const href = a.getAttribute('href');
      if (href.startsWith('http') || href.startsWith('#')) continue;
      links += 1;
      const answer = await fetch(new URL(href, frame.contentWindow.location.href), { method: 'HEAD' });
      if (!answer.ok) problems.push(page + ': link ' + href + ' ' + answer.status);
    }
  }
  document.title = problems.length ? 'BROKEN ' + problems.join(' | ')
                                   : 'OK pages=' + pages.length + ' images=' + images + ' links=' + links;
}
check().catch(e => { document.title = 'ERROR ' + e; });
</script></body></html>"#;

/// Serves the report folder (and the checker) until the test ends.
fn serve(root: PathBuf) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").expect("a local port");
    let port = listener.local_addr().expect("address").port();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let root = root.clone();
            std::thread::spawn(move || answer(stream, &root));
        }
    });
    port
}

fn answer(stream: TcpStream, root: &Path) {
    let mut reader = BufReader::new(&stream);
    let mut request = String::new();
    if reader.read_line(&mut request).is_err() {
        return;
    }
    // The headers, up to the empty line, are not needed.
    let mut line = String::new();
    while reader.read_line(&mut line).is_ok_and(|n| n > 2) {
        line.clear();
    }
    let mut parts = request.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let path = target
        .split('?')
        .next()
        .unwrap_or("/")
        .trim_start_matches('/');
    let body: Option<(Vec<u8>, &str)> = match path {
        "__check.html" => Some((CHECKER.as_bytes().to_vec(), "text/html")),
        "__pages" => {
            let mut pages: Vec<String> = std::fs::read_dir(root)
                .expect("report folder")
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".html"))
                .collect();
            pages.sort();
            Some((pages.join("\n").into_bytes(), "text/plain"))
        }
        _ if path.contains("..") => None,
        _ => std::fs::read(root.join(path)).ok().map(|bytes| {
            let kind = match Path::new(path).extension().and_then(|e| e.to_str()) {
                Some("html") => "text/html; charset=utf-8",
                Some("png") => "image/png",
                Some("jpg") => "image/jpeg",
                Some("svg") => "image/svg+xml",
                Some("json") => "application/json",
                _ => "application/octet-stream",
            };
            (bytes, kind)
        }),
    };
    let response = match body {
        Some((bytes, kind)) => {
            let mut head = format!(
                "HTTP/1.1 200 OK\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                bytes.len()
            )
            .into_bytes();
            if method != "HEAD" {
                head.extend_from_slice(&bytes);
            }
            head
        }
        None => {
            b"HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n".to_vec()
        }
    };
    let _ = (&stream).write_all(&response);
}

/// Chromium's flags for a closed machine: no sandbox (CI runs as root), no
/// background connections, a fresh profile.
fn browser(profile: &Path) -> Command {
    let mut command = Command::new(chromium());
    command.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ]);
    command.arg(format!("--user-data-dir={}", profile.display()));
    command
}

#[test]
#[ignore = "needs Debian's chromium: .ci/run installs it and runs this test with --ignored"]
fn the_report_loads_in_a_browser_with_every_image_and_link() {
    assert!(
        chromium().is_file(),
        "{} is missing: install Debian's chromium (or set CHROMIUM)",
        chromium().display()
    );
    let cache = tempfile::tempdir().expect("tempdir");
    let reports = tempfile::tempdir().expect("tempdir");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ci.toml");
    let outcome = eval::pipeline::run(&config, cache.path(), reports.path()).expect("the ci run");
    let port = serve(outcome.report_dir.clone());
    let profile = tempfile::tempdir().expect("tempdir");

    let dom = browser(profile.path())
        .args(["--virtual-time-budget=60000", "--dump-dom"])
        .arg(format!("http://127.0.0.1:{port}/__check.html"))
        .output()
        .expect("chromium runs");
    let dom = String::from_utf8_lossy(&dom.stdout);
    let title = dom
        .split("<title>")
        .nth(1)
        .and_then(|t| t.split("</title>").next())
        .unwrap_or("no title");
    assert!(title.starts_with("OK "), "the browser found: {title}");
    let count = |key: &str| -> u64 {
        title
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key))
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    assert!(count("pages=") >= 10, "{title}");
    assert!(count("images=") >= 30, "{title}");
    assert!(count("links=") >= 20, "{title}");

    let shot = profile.path().join("index.png");
    let status = browser(profile.path())
        .args(["--window-size=1200,2400"])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("http://127.0.0.1:{port}/index.html"))
        .status()
        .expect("chromium runs");
    assert!(status.success());
    let picture = image::open(&shot).expect("a screenshot").to_luma8();
    assert_eq!(picture.dimensions(), (1200, 2400));
    // A rendered page is not blank: text and tables darken many pixels.
    let dark = picture.pixels().filter(|p| p.0[0] < 128).count();
    assert!(
        dark > 10_000,
        "only {dark} dark pixels: the page looks blank"
    );
}
