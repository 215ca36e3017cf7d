//! Byte links a flight controller talks over: a serial port (serialport crate), UDP (we
//! listen) and TCP (we connect). Reads never block: a read with nothing waiting returns 0,
//! and [`Link::wake`] says what to wait for before reading again (the descriptor to be
//! readable, or the time of the next reconnection attempt).
//! A link that fails (cable pulled, peer gone) is reopened with a growing backoff, up to 2 s
//! between tries; the stage above keeps running and counts the reopenings.

use std::io::{ErrorKind, Read};
use std::net::{TcpStream, UdpSocket};
use std::time::{Duration, Instant};

enum Open {
    Serial(serialport::TTYPort),
    Udp(UdpSocket),
    Tcp(TcpStream),
}

/// Where a link goes, parsed from `serial:PATH:BAUD`, `udp:HOST:PORT` or `tcp:HOST:PORT`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    Serial { path: String, baud: u32 },
    Udp(String),
    Tcp(String),
}

impl Address {
    pub fn parse(s: &str) -> Result<Address, String> {
        let (kind, rest) = s.split_once(':').ok_or_else(|| format!("link `{s}`: expected serial:PATH:BAUD, udp:HOST:PORT or tcp:HOST:PORT"))?;
        match kind {
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| format!("link `{s}`: expected serial:PATH:BAUD, such as serial:/dev/ttyACM0:115200"))?;
                let baud = baud.parse().map_err(|_| format!("link `{s}`: baud rate `{baud}` is not a number"))?;
                Ok(Address::Serial { path: path.into(), baud })
            }
            "udp" => Ok(Address::Udp(rest.into())),
            "tcp" => Ok(Address::Tcp(rest.into())),
            other => Err(format!("link `{s}`: unknown kind `{other}`: expected serial, udp or tcp")),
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
            Some(Open::Udp(s)) => Wake::Readable(s.as_raw_fd()),
            Some(Open::Tcp(s)) => Wake::Readable(s.as_raw_fd()),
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
            Some(Open::Udp(s)) => s.recv(buf),
            Some(Open::Tcp(s)) => match s.read(buf) {
                Ok(0) => Err(ErrorKind::UnexpectedEof.into()),
                r => r,
            },
            None => Ok(0),
        };
        match result {
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => 0,
            Err(_) => {
                // Gone: try again after the backoff.
                self.open = None;
                self.retry_at = Instant::now() + self.backoff;
                0
            }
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
            let port = serialport::new(path, *baud).timeout(Duration::ZERO).open_native().map_err(|e| format!("serial port {path}: {e}"))?;
            Ok(Open::Serial(port))
        }
        Address::Udp(at) => {
            let s = UdpSocket::bind(at).map_err(|e| format!("udp:{at}: cannot listen: {e}"))?;
            s.set_nonblocking(true).map_err(|e| format!("udp:{at}: {e}"))?;
            Ok(Open::Udp(s))
        }
        Address::Tcp(at) => {
            let s = TcpStream::connect(at).map_err(|e| format!("tcp:{at}: cannot connect: {e}"))?;
            s.set_nonblocking(true).map_err(|e| format!("tcp:{at}: {e}"))?;
            Ok(Open::Tcp(s))
        }
    }
}
