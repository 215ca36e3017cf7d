//! Where `telemetry`'s packets come from, as a graph's `source` writes it.

use serde::{Deserialize, Serialize};

use crate::telemetry::links::Address;

/// Where the drone's packets come from: decoded once, where the graph is read, and refused
/// there with what was expected.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub enum PacketSource {
    /// The simulated quadcopter.
    Sim,
    /// A telemetry log, replayed.
    Tlog(String),
    /// An ArduPilot DataFlash log.
    Bin(String),
    /// A PX4 ULog.
    Ulog(String),
    /// A live link: a serial port, UDP or TCP.
    Link(Address),
}

impl TryFrom<String> for PacketSource {
    type Error = String;

    fn try_from(text: String) -> Result<PacketSource, String> {
        Ok(match text.split_once(':').unwrap_or((&text, "")) {
            ("sim", "") => PacketSource::Sim,
            ("tlog", path) => PacketSource::Tlog(path.to_string()),
            ("bin", path) => PacketSource::Bin(path.to_string()),
            ("ulog", path) => PacketSource::Ulog(path.to_string()),
            _ => PacketSource::Link(Address::parse(&text)?),
        })
    }
}

impl From<PacketSource> for String {
    fn from(s: PacketSource) -> String {
        match s {
            PacketSource::Sim => "sim".to_string(),
            PacketSource::Tlog(path) => format!("tlog:{path}"),
            PacketSource::Bin(path) => format!("bin:{path}"),
            PacketSource::Ulog(path) => format!("ulog:{path}"),
            PacketSource::Link(address) => address.to_string(),
        }
    }
}

crate::kinds::params::string_schema!(
    PacketSource,
    "^(sim|tlog:.*|bin:.*|ulog:.*|serial:.+:[0-9]+|(udp|udpin|udpout|tcp|tcpin):.+:[0-9]+)$"
);

#[cfg(test)]
mod tests {
    use super::*;

    /// Every form of source reads into its kind and writes back as a graph would take it
    /// again; a link of no known form is refused with what was expected.
    #[test]
    fn a_source_reads_into_its_kind_and_back() {
        let read = |t: &str| PacketSource::try_from(t.to_string());
        assert_eq!(read("sim").unwrap(), PacketSource::Sim);
        assert_eq!(read("tlog:a/b.tlog").unwrap(), PacketSource::Tlog("a/b.tlog".into()));
        assert_eq!(read("bin:x.bin").unwrap(), PacketSource::Bin("x.bin".into()));
        assert_eq!(read("ulog:x.ulg").unwrap(), PacketSource::Ulog("x.ulg".into()));
        let serial = read("serial:/dev/ttyACM0:115200").unwrap();
        assert_eq!(serial, PacketSource::Link(Address::Serial { path: "/dev/ttyACM0".into(), baud: 115200 }));
        for text in ["sim", "tlog:a.tlog", "serial:/dev/ttyACM0:115200", "udpout:10.0.0.2:14550", "tcpin:0.0.0.0:5760"]
        {
            assert_eq!(String::from(read(text).unwrap()), text);
        }
        assert_eq!(String::from(read("udpin:127.0.0.1:14550").unwrap()), "udp:127.0.0.1:14550");
        let err = read("udp:nowhere").unwrap_err();
        assert!(err.contains("expected HOST:PORT"), "{err}");
        assert!(read("sim:1").is_err());
        assert!(read("smi").is_err());
    }
}
