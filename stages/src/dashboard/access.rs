//! Who may see the dashboard. Two checks on every request, before any route:
//! - **the Host header**: an IP address, `localhost`, or a name given in `hosts`. A page on
//!   another site can make a browser on the field laptop talk to this port through a name
//!   of its own that it points here (DNS rebinding); the browser then sends that name, and
//!   is refused;
//! - **the token**, where the dashboard listens beyond this machine (any address but a
//!   loopback one): the one in `token_file`, or one made for the run and printed with the URL.
//!   A browser gives it once as `?token=…` and keeps it as a cookie for the page's stream and
//!   frames; a script may send `Authorization: Bearer …` instead.

use std::net::{IpAddr, SocketAddr};
use std::path::Path;

/// The cookie a browser keeps the token in.
const COOKIE: &str = "posewatch_token";

/// The shortest token taken from a file: 16 characters of hex are 64 bits.
pub const MIN_TOKEN_CHARS: usize = 16;

/// The checks of a server's `listen` and `hosts` parameters, as a stage's check gives them.
pub fn check_listen(listen: &str, hosts: &[String]) -> Result<(), (&'static str, String)> {
    listen
        .parse::<SocketAddr>()
        .map_err(|e| ("listen", format!("`{listen}`: {e}; expected IP:PORT, such as 127.0.0.1:8080")))?;
    if let Some(bad) =
        hosts.iter().find(|h| h.is_empty() || !h.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'.'))
    {
        return Err(("hosts", format!("`{bad}`: expected a host name of letters, digits, `-` and `.` (such as field-laptop.local), without a port")));
    }
    Ok(())
}

/// The URL a client on this machine opens for a server on `addr` (one on every address is
/// reached by loopback): `scheme://IP:PORT` and `rest` (a path, the token's query).
pub fn local_url(scheme: &str, addr: SocketAddr, rest: &str) -> String {
    if addr.ip().is_unspecified() {
        format!("{scheme}://127.0.0.1:{}{rest}", addr.port())
    } else {
        format!("{scheme}://{addr}{rest}")
    }
}

/// Writes `text` readable by this user only: a server's URL may carry the token.
pub fn write_private(path: &Path, text: &str) -> Result<(), String> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    f.write_all(text.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))
}

pub struct Access {
    token: Option<String>,
    /// Names besides IP addresses and `localhost` that a request's Host may give, lower case.
    hosts: Vec<String>,
}

/// What a request shows of itself to [`Access::admit`].
pub struct Credentials<'a> {
    pub host: Option<&'a str>,
    pub query: &'a str,
    pub cookie: Option<&'a str>,
    pub authorization: Option<&'a str>,
}

/// Why a request is refused: the status line and a sentence for the person who sent it.
pub struct Refusal {
    pub status: &'static str,
    pub message: String,
}

impl Access {
    /// The access for a dashboard on `addr`. A token is needed unless `addr` is loopback:
    /// read from `token_file` if one is given, else made now from the system's randomness.
    pub fn new(addr: SocketAddr, token_file: Option<&Path>, hosts: &[String]) -> Result<Access, String> {
        let token = match token_file {
            Some(path) => Some(read_token(path)?),
            None if addr.ip().is_loopback() => None,
            None => Some(make_token()?),
        };
        Ok(Access::of(token, hosts))
    }

    /// The access for a server on `listen` (IP:PORT, as its stage's check has it).
    pub fn for_listen(listen: &str, token_file: Option<&Path>, hosts: &[String]) -> Result<Access, String> {
        let addr: SocketAddr = listen.parse().map_err(|e| format!("listen `{listen}`: {e}"))?;
        Access::new(addr, token_file, hosts)
    }

    /// An access with this token (a script's, or the fuzz target's).
    pub fn with_token(token: &str, hosts: &[String]) -> Access {
        Access::of(Some(token.to_string()), hosts)
    }

    /// Host names are compared without case, as DNS compares them.
    fn of(token: Option<String>, hosts: &[String]) -> Access {
        Access { token, hosts: hosts.iter().map(|h| h.to_ascii_lowercase()).collect() }
    }

    pub fn token(&self) -> Option<&str> {
        self.token.as_deref()
    }

    /// Whether the token came in the query (the browser should then keep it as a cookie).
    pub fn admit(&self, c: &Credentials) -> Result<bool, Refusal> {
        let host = c.host.ok_or_else(|| Refusal {
            status: "400 Bad Request",
            message: "no Host header: HTTP/1.1 needs one".into(),
        })?;
        if !self.host_allowed(host) {
            return Err(Refusal { status: "403 Forbidden", message: format!("Host `{host}` is not this dashboard's name: open it by this machine's IP address, or add the name to the dashboard's `hosts`") });
        }
        let Some(token) = self.token.as_deref() else { return Ok(false) };
        let from_query = c.query.split('&').find_map(|kv| kv.strip_prefix("token="));
        let from_cookie =
            c.cookie.and_then(|v| v.split(';').find_map(|kv| kv.trim().strip_prefix(COOKIE)?.strip_prefix('=')));
        let from_header = c.authorization.and_then(|v| v.trim().strip_prefix("Bearer ")).map(str::trim);
        if from_query.is_some_and(|t| same(t, token)) {
            return Ok(true);
        }
        if from_cookie.into_iter().chain(from_header).any(|t| same(t, token)) {
            return Ok(false);
        }
        Err(Refusal { status: "401 Unauthorized", message: "this dashboard needs its token: open the URL the run printed (it ends in ?token=…), or the one in dashboard.url in its output folder".into() })
    }

    /// The header that makes a browser keep the token for the page's other requests.
    pub fn cookie_header(&self) -> String {
        self.token
            .as_deref()
            .map_or(String::new(), |t| format!("Set-Cookie: {COOKIE}={t}; Path=/; HttpOnly; SameSite=Strict\r\n"))
    }

    fn host_allowed(&self, host: &str) -> bool {
        let name = strip_port(host);
        let bare = name.trim_start_matches('[').trim_end_matches(']');
        bare.parse::<IpAddr>().is_ok()
            || bare.eq_ignore_ascii_case("localhost")
            || self.hosts.iter().any(|h| h.eq_ignore_ascii_case(bare))
    }
}

/// `name:port`, `[v6]:port`, `name` or `[v6]` without its port.
fn strip_port(host: &str) -> &str {
    if host.starts_with('[') {
        return host.find(']').map_or(host, |end| &host[..=end]);
    }
    match host.rsplit_once(':') {
        Some((name, port)) if !name.contains(':') && port.bytes().all(|b| b.is_ascii_digit()) => name,
        _ => host,
    }
}

/// Compares in time that does not depend on where the two first differ.
fn same(given: &str, token: &str) -> bool {
    let (a, b) = (given.as_bytes(), token.as_bytes());
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

fn read_token(path: &Path) -> Result<String, String> {
    let what = format!("dashboard token_file `{}`", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| format!("{what}: {e}; write a token of at least {MIN_TOKEN_CHARS} letters and digits into it (such as `head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \\n' > {}`), or leave token_file out and the run makes one", path.display()))?;
    let token = text.trim();
    if token.len() < MIN_TOKEN_CHARS || !token.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_') {
        return Err(format!("{what}: holds {} characters{}; expected at least {MIN_TOKEN_CHARS} letters, digits, `-` or `_` on one line", token.chars().count(), if token.bytes().all(|b| b.is_ascii_graphic()) { "" } else { " with spaces or symbols" }));
    }
    Ok(token.to_string())
}

/// 128 bits from the kernel's randomness, as hex.
fn make_token() -> Result<String, String> {
    use std::io::Read;
    let mut bytes = [0u8; 16];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(|e| format!("cannot make the dashboard's token from /dev/urandom: {e}; give one in token_file"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn creds<'a>(host: &'a str, query: &'a str, cookie: Option<&'a str>) -> Credentials<'a> {
        Credentials { host: Some(host), query, cookie, authorization: None }
    }

    #[test]
    fn hosts_are_addresses_localhost_or_names_given() {
        let a = Access::new("127.0.0.1:8080".parse().unwrap(), None, &["Field-Laptop.local".into()]).unwrap();
        for ok in [
            "127.0.0.1:8080",
            "192.168.1.20:8080",
            "[::1]:8080",
            "[fe80::1]",
            "localhost:8080",
            "LOCALHOST",
            "field-laptop.local:8080",
        ] {
            assert!(a.admit(&creds(ok, "", None)).is_ok(), "{ok}");
        }
        for bad in ["evil.example:8080", "127.0.0.1.evil.example", "localhost.evil:8080", "field-laptop.local.evil"] {
            assert_eq!(a.admit(&creds(bad, "", None)).err().map(|r| r.status), Some("403 Forbidden"), "{bad}");
        }
        assert_eq!(
            a.admit(&Credentials { host: None, query: "", cookie: None, authorization: None }).err().map(|r| r.status),
            Some("400 Bad Request")
        );
    }

    #[test]
    fn beyond_loopback_the_token_is_needed_by_query_cookie_or_bearer() {
        let a = Access::new("0.0.0.0:8080".parse().unwrap(), None, &[]).unwrap();
        let token = a.token().unwrap().to_string();
        assert_eq!(token.len(), 32);
        let query = format!("v=1&token={token}");
        let cookie = format!("other=1; posewatch_token={token}");
        assert_eq!(a.admit(&creds("10.0.0.2:8080", &query, None)).ok(), Some(true));
        assert_eq!(a.admit(&creds("10.0.0.2:8080", "", Some(&cookie))).ok(), Some(false));
        let bearer = format!("Bearer {token}");
        assert_eq!(
            a.admit(&Credentials { host: Some("10.0.0.2"), query: "", cookie: None, authorization: Some(&bearer) })
                .ok(),
            Some(false)
        );
        // The last digit changed to one it is not: a fixed `0` would be right one run in 16.
        let last = if token.ends_with('0') { '1' } else { '0' };
        let wrong = format!("token={}{last}", &token[..31]);
        for (q, c) in [("", None), (wrong.as_str(), None), ("", Some("posewatch_token=abc")), ("token=", None)] {
            assert_eq!(
                a.admit(&creds("10.0.0.2:8080", q, c)).err().map(|r| r.status),
                Some("401 Unauthorized"),
                "{q} {c:?}"
            );
        }
        let other = Access::new("0.0.0.0:8080".parse().unwrap(), None, &[]).unwrap();
        assert_ne!(other.token(), a.token(), "each run makes its own");
        assert!(Access::new("127.0.0.1:8080".parse().unwrap(), None, &[]).unwrap().token().is_none());
    }

    #[test]
    fn a_token_file_must_hold_a_token() {
        let dir = tempfile::tempdir().unwrap();
        let addr: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let missing = dir.path().join("missing");
        let e = Access::new(addr, Some(&missing), &[]).err().unwrap();
        assert!(e.contains("missing") && e.contains("at least 16"), "{e}");
        let short = dir.path().join("short");
        std::fs::write(&short, "abc\n").unwrap();
        let e = Access::new(addr, Some(&short), &[]).err().unwrap();
        assert!(e.contains("holds 3 characters") && e.contains("short"), "{e}");
        let good = dir.path().join("good");
        std::fs::write(&good, "  0123456789abcdef-XYZ\n").unwrap();
        assert_eq!(Access::new(addr, Some(&good), &[]).unwrap().token(), Some("0123456789abcdef-XYZ"));
        // A file given is used on loopback too.
        assert!(Access::new("127.0.0.1:0".parse().unwrap(), Some(&good), &[]).unwrap().token().is_some());
    }
}
