//! A minimal W3C WebDriver client over plain HTTP/1.1 on loopback: the handful of commands the
//! dashboard's browser test needs (session, navigation, elements, scripts, screenshots, and
//! chromedriver's browser log and DevTools extensions). Blocking, one connection per command.

use std::{
    io::{Read, Write},
    net::TcpStream,
    time::Duration,
};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

/// The key under which WebDriver returns an element's reference.
const ELEMENT_KEY: &str = "element-6066-11e4-a52e-4f735466cecf";

/// One WebDriver session.
pub struct Browser {
    port: u16,
    session: String,
}

/// An element of the page, by its WebDriver reference.
pub struct Element<'a> {
    browser: &'a Browser,
    id: String,
}

/// Sends `body` (JSON, or nothing) to `path` on the driver at `port`: the reply's `value`, or the
/// driver's error as an error.
fn command(port: u16, method: &str, path: &str, body: Option<&Value>) -> Result<Value> {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).context("connect to the driver")?;
    stream.set_read_timeout(Some(Duration::from_secs(60)))?;
    let body = body.map(Value::to_string).unwrap_or_default();
    let request = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(request.as_bytes())?;
    let reply = read_reply(&mut stream).with_context(|| format!("{method} {path}"))?;
    let reply: Value = serde_json::from_str(&reply)
        .with_context(|| format!("{method} {path}: not JSON: {reply:?}"))?;
    let value = reply.get("value").cloned().unwrap_or(Value::Null);
    if let Some(error) = value.get("error").and_then(Value::as_str) {
        bail!(
            "{method} {path}: {error}: {}",
            value["message"].as_str().unwrap_or_default()
        );
    }
    Ok(value)
}

/// Reads one HTTP/1.1 reply with a `Content-Length` body (the driver may keep the connection
/// open, so the body's length, not the end of the stream, ends it): the body as text.
fn read_reply(stream: &mut TcpStream) -> Result<String> {
    let mut received = Vec::new();
    let mut buffer = [0_u8; 64 * 1024];
    let body_start = loop {
        if let Some(end) = received.windows(4).position(|w| w == b"\r\n\r\n") {
            break end + 4;
        }
        let read = stream.read(&mut buffer)?;
        if read == 0 {
            bail!("the driver closed the connection before its reply's headers ended");
        }
        received.extend_from_slice(&buffer[..read]);
    };
    let head = String::from_utf8_lossy(&received[..body_start]).to_ascii_lowercase();
    let length: usize = head
        .lines()
        .find_map(|line| line.strip_prefix("content-length:"))
        .and_then(|value| value.trim().parse().ok())
        .with_context(|| format!("a reply without a Content-Length: {head:?}"))?;
    while received.len() < body_start + length {
        let read = stream.read(&mut buffer)?;
        if read == 0 {
            bail!("the driver closed the connection in the middle of its reply");
        }
        received.extend_from_slice(&buffer[..read]);
    }
    String::from_utf8(received[body_start..body_start + length].to_vec())
        .context("a reply that is not UTF-8")
}

impl Browser {
    /// Opens a session with `capabilities` on the driver listening on `port`.
    pub fn open(port: u16, capabilities: Value) -> Result<Browser> {
        let body = json!({ "capabilities": { "alwaysMatch": capabilities } });
        let value = command(port, "POST", "/session", Some(&body))?;
        let session = value["sessionId"]
            .as_str()
            .with_context(|| format!("no session id in {value}"))?
            .to_owned();
        Ok(Browser { port, session })
    }

    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Result<Value> {
        let path = format!("/session/{}{path}", self.session);
        command(self.port, method, &path, body.as_ref())
    }

    /// Navigates to `url`.
    pub fn goto(&self, url: &str) -> Result<()> {
        self.call("POST", "/url", Some(json!({ "url": url })))
            .map(drop)
    }

    /// The first element matching the CSS `selector`.
    pub fn find(&self, selector: &str) -> Result<Element<'_>> {
        let value = self.call(
            "POST",
            "/element",
            Some(json!({ "using": "css selector", "value": selector })),
        )?;
        let id = value[ELEMENT_KEY]
            .as_str()
            .with_context(|| format!("no element reference in {value}"))?
            .to_owned();
        Ok(Element { browser: self, id })
    }

    /// Clicks the first element matching the CSS `selector`. A live page may render that element
    /// anew between finding and clicking it (WebDriver's "stale element reference"): it is then
    /// found again and clicked, up to five times.
    pub fn click(&self, selector: &str) -> Result<()> {
        let mut stale = 0;
        loop {
            match self.find(selector)?.click() {
                Err(error) if stale < 5 && format!("{error:#}").contains("stale element") => {
                    stale += 1;
                }
                outcome => return outcome,
            }
        }
    }

    /// Waits up to `timeout` for an element matching `selector`.
    pub async fn wait_for(&self, selector: &str, timeout: Duration) -> Result<Element<'_>> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match self.find(selector) {
                Ok(element) => return Ok(element),
                Err(error) if std::time::Instant::now() >= deadline => {
                    return Err(error.context(format!("waiting for {selector}")));
                }
                Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
            }
        }
    }

    /// Runs `script` in the page (a function body: `return` gives the value).
    pub fn execute(&self, script: &str) -> Result<Value> {
        self.call(
            "POST",
            "/execute/sync",
            Some(json!({ "script": script, "args": [] })),
        )
    }

    /// A PNG screenshot of the viewport.
    pub fn screenshot(&self) -> Result<Vec<u8>> {
        let value = self.call("GET", "/screenshot", None)?;
        decode_base64(
            value
                .as_str()
                .context("a screenshot that is not a string")?,
        )
    }

    /// chromedriver's browser log since the last call.
    pub fn browser_log(&self) -> Result<Value> {
        self.call("POST", "/se/log", Some(json!({ "type": "browser" })))
    }

    /// One Chrome DevTools Protocol command through chromedriver.
    pub fn devtools(&self, command: &str, params: Value) -> Result<Value> {
        self.call(
            "POST",
            "/goog/cdp/execute",
            Some(json!({ "cmd": command, "params": params })),
        )
    }

    /// Ends the session (the browser quits).
    pub fn close(&self) -> Result<()> {
        self.call("DELETE", "", None).map(drop)
    }
}

impl Element<'_> {
    /// Types `text` into the element.
    pub fn send_keys(&self, text: &str) -> Result<()> {
        let path = format!("/element/{}/value", self.id);
        self.browser
            .call("POST", &path, Some(json!({ "text": text })))
            .map(drop)
    }

    /// Clicks the element.
    pub fn click(&self) -> Result<()> {
        let path = format!("/element/{}/click", self.id);
        self.browser.call("POST", &path, Some(json!({}))).map(drop)
    }
}

/// Decodes standard base64 (with padding), as WebDriver sends screenshots.
fn decode_base64(text: &str) -> Result<Vec<u8>> {
    let digit = |c: u8| -> Result<u32> {
        Ok(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => bail!("not base64: {:?}", c as char),
        }
        .into())
    };
    let text: Vec<u8> = text.bytes().filter(|c| !c.is_ascii_whitespace()).collect();
    let mut bytes = Vec::with_capacity(text.len() / 4 * 3);
    for chunk in text.chunks(4) {
        let data: Vec<u8> = chunk.iter().copied().take_while(|&c| c != b'=').collect();
        let mut word = 0_u32;
        for &c in &data {
            word = (word << 6) | digit(c)?;
        }
        word <<= 6 * (4 - data.len() as u32);
        let word = word.to_be_bytes();
        bytes.extend_from_slice(&word[1..data.len().max(1)]);
    }
    Ok(bytes)
}

#[test]
fn base64_decodes_every_padding() {
    assert_eq!(decode_base64("TWFu").unwrap(), b"Man");
    assert_eq!(decode_base64("TWE=").unwrap(), b"Ma");
    assert_eq!(decode_base64("TQ==").unwrap(), b"M");
    assert!(decode_base64("T!==").is_err());
}
