//! Byte links a flight controller talks over: a serial port (serialport crate), UDP (we
//! listen, or send to the vehicle's address) and TCP (we connect, or listen). Packets can go
//! back the same way ([`Link::write`]: the stage's HEARTBEAT and stream requests). Reads never block: a read with nothing waiting returns 0,
//! and [`Link::wake`] says what to wait for before reading again (the descriptor to be
//! readable, or the time of the next reconnection attempt).
//! A link that fails (cable pulled, peer gone) is reopened with a growing backoff, up to 2 s
//! between tries; the stage above keeps running and counts the reopenings.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

enum Open {
    Serial(serialport::TTYPort),
    /// Listening; the last peer heard is where a GCS's own messages go back to.
    Udp {
        socket: UdpSocket,
        peer: Option<SocketAddr>,
    },
    /// Sending to one address (and taking what comes back from it).
    UdpOut(UdpSocket),
    Tcp(TcpStream),
    /// Listening for the vehicle (or a router) to connect; one connection at a time.
    TcpIn {
        listener: TcpListener,
        conn: Option<TcpStream>,
        had: bool,
    },
}

/// Where a link goes, in pymavlink's and MAVProxy's spellings: `serial:PATH:BAUD`,
/// `udp:HOST:PORT` or `udpin:HOST:PORT` (listen), `udpout:HOST:PORT` (send to it),
/// `tcp:HOST:PORT` (connect) and `tcpin:HOST:PORT` (listen for one connection).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    Serial { path: String, baud: u32 },
    Udp(String),
    UdpOut(String),
    Tcp(String),
    TcpIn(String),
}

const SPELLINGS: &str = "serial:PATH:BAUD, udp:HOST:PORT or udpin:HOST:PORT (listen), udpout:HOST:PORT (send to), tcp:HOST:PORT (connect) or tcpin:HOST:PORT (listen)";

impl Address {
    pub fn parse(s: &str) -> Result<Address, String> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| format!("link `{s}`: expected {SPELLINGS}"))?;
        let host_port = |rest: &str| -> Result<String, String> {
            match rest.rsplit_once(':') {
                Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => Ok(rest.to_string()),
                _ => Err(format!("link `{s}`: `{rest}`: expected HOST:PORT, such as 127.0.0.1:14550")),
            }
        };
        match kind {
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| {
                    format!("link `{s}`: expected serial:PATH:BAUD, such as serial:/dev/ttyACM0:115200")
                })?;
                let baud = baud.parse().map_err(|_| format!("link `{s}`: baud rate `{baud}` is not a number"))?;
                Ok(Address::Serial { path: path.into(), baud })
            }
            "udp" | "udpin" => Ok(Address::Udp(host_port(rest)?)),
            "udpout" => Ok(Address::UdpOut(host_port(rest)?)),
            "tcp" => Ok(Address::Tcp(host_port(rest)?)),
            "tcpin" => Ok(Address::TcpIn(host_port(rest)?)),
            other => Err(format!("link `{s}`: unknown kind `{other}`: expected {SPELLINGS}")),
        }
    }
}

/// The address in the spelling [`Address::parse`] reads (`udpin:` as `udp:`).
impl std::fmt::Display for Address {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Address::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            Address::Udp(a) => write!(f, "udp:{a}"),
            Address::UdpOut(a) => write!(f, "udpout:{a}"),
            Address::Tcp(a) => write!(f, "tcp:{a}"),
            Address::TcpIn(a) => write!(f, "tcpin:{a}"),
        }
    }
}

pub struct Link {
    address: Address,
    open: Option<Open>,
    retry_at: Instant,
    backoff: Duration,
    pub reopened: u64,
}

/// What a link waits for: its descriptor to be readable, or a time to try it again.
pub enum Wake {
    Readable(std::os::fd::RawFd),
    At(Instant),
}

const FIRST_BACKOFF: Duration = Duration::from_millis(100);
const MAX_BACKOFF: Duration = Duration::from_secs(2);
/// How long a TCP connection may take to be made: a peer that never answers (a dropped SYN)
/// would otherwise hold the stage for the system's two minutes.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

impl Link {
    /// Opens the link once, so that a wrong path or a port in use is an error at start-up.
    pub fn open(address: Address) -> Result<Link, String> {
        let open = connect(&address)?;
        Ok(Link { address, open: Some(open), retry_at: Instant::now(), backoff: FIRST_BACKOFF, reopened: 0 })
    }

    /// What to wait for before the next read: the link's descriptor, or, while it is down,
    /// the time of the next attempt to reopen it.
    pub fn wake(&self) -> Wake {
        use std::os::fd::AsRawFd;
        match &self.open {
            Some(Open::Serial(p)) => Wake::Readable(p.as_raw_fd()),
            Some(Open::Udp { socket, .. }) => Wake::Readable(socket.as_raw_fd()),
            Some(Open::UdpOut(s)) => Wake::Readable(s.as_raw_fd()),
            Some(Open::Tcp(s)) => Wake::Readable(s.as_raw_fd()),
            Some(Open::TcpIn { conn: Some(c), .. }) => Wake::Readable(c.as_raw_fd()),
            Some(Open::TcpIn { listener, conn: None, .. }) => Wake::Readable(listener.as_raw_fd()),
            None => Wake::At(self.retry_at),
        }
    }

    /// Reads what is waiting into `buf`; 0 if nothing is (or the link is down for now).
    pub fn read(&mut self, buf: &mut [u8]) -> usize {
        if self.open.is_none() {
            if Instant::now() < self.retry_at {
                return 0;
            }
            match connect(&self.address) {
                Ok(o) => {
                    self.open = Some(o);
                    self.reopened += 1;
                    self.backoff = FIRST_BACKOFF;
                }
                Err(_) => {
                    self.retry_at = Instant::now() + self.backoff;
                    self.backoff = (self.backoff * 2).min(MAX_BACKOFF);
                    return 0;
                }
            }
        }
        let result = match self.open.as_mut() {
            Some(Open::Serial(p)) => p.read(buf),
            Some(Open::Udp { socket, peer }) => socket.recv_from(buf).map(|(n, from)| {
                *peer = Some(from);
                n
            }),
            Some(Open::UdpOut(s)) => s.recv(buf),
            Some(Open::Tcp(s)) => match s.read(buf) {
                Ok(0) => Err(ErrorKind::UnexpectedEof.into()),
                r => r,
            },
            Some(Open::TcpIn { listener, conn, had }) => {
                return read_accepted(listener, conn, had, buf, &mut self.reopened)
            }
            None => Ok(0),
        };
        match result {
            Ok(n) => n,
            // A UDP socket sent to a port nobody listens on gets the ICMP back as an error on
            // its next call: the vehicle is not there yet, not a broken link.
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted | ErrorKind::ConnectionRefused
                ) =>
            {
                0
            }
            Err(_) => {
                // Gone: try again after the backoff.
                self.open = None;
                self.retry_at = Instant::now() + self.backoff;
                0
            }
        }
    }

    /// Sends `bytes` (a whole packet) to the other end, if it can go now: a link that is
    /// down, a UDP listener that has heard no one yet, or a full buffer drop it. Never blocks.
    pub fn write(&mut self, bytes: &[u8]) -> bool {
        let sent = match self.open.as_mut() {
            Some(Open::Serial(p)) => p.write(bytes).map(|n| n == bytes.len()),
            Some(Open::Udp { socket, peer: Some(to) }) => socket.send_to(bytes, *to).map(|n| n == bytes.len()),
            Some(Open::UdpOut(s)) => s.send(bytes).map(|n| n == bytes.len()),
            Some(Open::Tcp(s)) | Some(Open::TcpIn { conn: Some(s), .. }) => s.write(bytes).map(|n| n == bytes.len()),
            _ => Ok(false),
        };
        sent.unwrap_or(false)
    }
}

/// A listening TCP link: takes a waiting connection, then reads from it; a closed one is
/// dropped and the next connection taken (each after the first counted as a reopening).
fn read_accepted(
    listener: &TcpListener,
    conn: &mut Option<TcpStream>,
    had: &mut bool,
    buf: &mut [u8],
    reopened: &mut u64,
) -> usize {
    if conn.is_none() {
        match listener.accept() {
            Ok((c, _)) if c.set_nonblocking(true).is_ok() => {
                *conn = Some(c);
                *reopened += *had as u64;
                *had = true;
            }
            _ => return 0,
        }
    }
    let Some(c) = conn.as_mut() else { return 0 };
    match c.read(buf) {
        Ok(0) => {
            *conn = None;
            0
        }
        Ok(n) => n,
        Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::Interrupted) => 0,
        Err(_) => {
            *conn = None;
            0
        }
    }
}

fn connect(address: &Address) -> Result<Open, String> {
    match address {
        Address::Serial { path, baud } => {
            if !std::path::Path::new(path).exists() {
                return Err(format!("serial port {path}: no such device"));
            }
            // No timeout: the stage reads only when its waiter has seen bytes waiting.
            let port = serialport::new(path, *baud)
                .timeout(Duration::ZERO)
                .open_native()
                .map_err(|e| format!("serial port {path}: {e}"))?;
            Ok(Open::Serial(port))
        }
        Address::Udp(at) => {
            let s = UdpSocket::bind(at).map_err(|e| format!("udp:{at}: cannot listen: {e}"))?;
            s.set_nonblocking(true).map_err(|e| format!("udp:{at}: {e}"))?;
            room_for_bursts(&s);
            Ok(Open::Udp { socket: s, peer: None })
        }
        Address::UdpOut(to) => {
            let s = UdpSocket::bind("0.0.0.0:0")
                .and_then(|s| s.connect(to.as_str()).map(|_| s))
                .map_err(|e| format!("udpout:{to}: cannot send there: {e}"))?;
            s.set_nonblocking(true).map_err(|e| format!("udpout:{to}: {e}"))?;
            room_for_bursts(&s);
            Ok(Open::UdpOut(s))
        }
        Address::Tcp(at) => {
            let addrs: Vec<SocketAddr> =
                at.to_socket_addrs().map_err(|e| format!("tcp:{at}: cannot resolve: {e}"))?.collect();
            let mut last = None;
            for a in &addrs {
                match TcpStream::connect_timeout(a, CONNECT_TIMEOUT) {
                    Ok(s) => {
                        s.set_nonblocking(true).map_err(|e| format!("tcp:{at}: {e}"))?;
                        return Ok(Open::Tcp(s));
                    }
                    Err(e) => last = Some(e),
                }
            }
            Err(format!("tcp:{at}: cannot connect: {}", last.map_or("no address".to_string(), |e| e.to_string())))
        }
        Address::TcpIn(at) => {
            let l = TcpListener::bind(at).map_err(|e| format!("tcpin:{at}: cannot listen: {e}"))?;
            l.set_nonblocking(true).map_err(|e| format!("tcpin:{at}: {e}"))?;
            Ok(Open::TcpIn { listener: l, conn: None, had: false })
        }
    }
}

/// What a UDP socket may hold before the stage reads it. The kernel's default (about 200
/// kB, some 270 datagrams) is a quarter of a second of a 1 kHz router's stream: a stage held
/// off its core that long (a busy companion computer) lost datagrams. 4 MB is asked for; the
/// kernel gives at most `net.core.rmem_max`, which is then the bound.
fn room_for_bursts(s: &UdpSocket) {
    use std::os::fd::AsRawFd;
    let bytes: libc::c_int = 4 << 20;
    // SAFETY: setsockopt on a socket this function borrows, with a c_int the call only reads.
    // A refusal leaves the kernel's default, which works, with less room.
    unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&bytes as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}
