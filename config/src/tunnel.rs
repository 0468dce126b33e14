//! `[tunnel]`: which of the mesh's services the Zenoh tunnel offers to other hosts, and at
//! what share of their samples. Read by `hexmesh-tunnel` on the control host.
// `!(x > 0.0)` on purpose: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::Check;
use hexmesh_robot::tomlfile::ConfigError;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TunnelConfig {
    /// Zenoh endpoints the tunnel listens on (`tcp/ADDR:PORT`); a base station connects here.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Zenoh endpoints the tunnel connects to (a base station that listens).
    #[serde(default)]
    pub connect: Vec<String>,
    /// A full Zenoh configuration file (JSON5) instead of `listen` and `connect`: TLS,
    /// user/password authentication, access control. Relative to the launch file.
    pub zenoh_config: Option<String>,
    /// The relay's pass: it takes the mesh's samples and the tunnel moves them every this
    /// many ms.
    #[serde(default = "poll_ms")]
    #[schemars(range(min = 1, max = 1000), extend("x-unit" = "ms"))]
    pub poll_ms: u64,
    /// The services offered, first matching rule wins; a service no rule matches stays on
    /// the control host.
    pub topic: Vec<TopicRule>,
}

#[derive(Debug, Clone, Deserialize, serde::Serialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TopicRule {
    /// A glob over service names (`*` matches any run of characters).
    pub services: String,
    /// Offer every `every`-th sample by its publisher's count (20 of a 1 kHz topic: 50 Hz).
    #[serde(default = "one")]
    #[schemars(range(min = 1))]
    pub every: u64,
}

fn poll_ms() -> u64 {
    10
}

fn one() -> u64 {
    1
}

impl TunnelConfig {
    pub(crate) fn validate(&self, c: &Check) -> Result<(), ConfigError> {
        if self.listen.is_empty() && self.connect.is_empty() && self.zenoh_config.is_none() {
            return Err(c.key(
                "tunnel.listen",
                "give `listen` or `connect` endpoints (or a `zenoh_config` file): a tunnel nobody can reach carries nothing",
            ));
        }
        for (key, list) in [
            ("tunnel.listen", &self.listen),
            ("tunnel.connect", &self.connect),
        ] {
            if let Some(e) = list.iter().find(|e| !valid_endpoint(e)) {
                return Err(c.key(
                    key,
                    format!("`{e}` is not a Zenoh endpoint such as `tcp/192.168.1.10:7447`"),
                ));
            }
        }
        if self.topic.is_empty() {
            return Err(c.key(
                "tunnel.topic",
                "name at least one `[[tunnel.topic]]` (services = \"hexmesh/*\" offers everything)",
            ));
        }
        for (i, t) in self.topic.iter().enumerate() {
            if t.services.is_empty() {
                return Err(c.key_in("tunnel.topic", i, "services", "must not be empty"));
            }
        }
        Ok(())
    }

    /// The rule of service `name`: its `every`, or None if the service stays home.
    pub fn every_of(&self, name: &str) -> Option<u64> {
        self.topic
            .iter()
            .find(|t| crate::glob_match(&t.services, name))
            .map(|t| t.every)
    }
}

/// `proto/host:port` with a known Zenoh transport and a port.
fn valid_endpoint(e: &str) -> bool {
    let Some((proto, addr)) = e.split_once('/') else {
        return false;
    };
    let known = [
        "tcp",
        "udp",
        "tls",
        "quic",
        "ws",
        "unixsock-stream",
        "vsock",
    ];
    known.contains(&proto)
        && (proto == "unixsock-stream"
            || addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_checked() {
        assert!(valid_endpoint("tcp/198.18.0.1:7447"));
        assert!(valid_endpoint("tcp/[::1]:7447"));
        assert!(!valid_endpoint("198.18.0.1:7447"));
        assert!(!valid_endpoint("tcp/198.18.0.1"));
        assert!(!valid_endpoint("tcp/host:99999"));
        assert!(!valid_endpoint("smoke/host:1"));
    }

    #[test]
    fn a_tunnel_that_cannot_work_is_refused() {
        let c = Check {
            file: "launch.toml",
            text: "",
        };
        let parse = |t: &str| -> TunnelConfig { toml::from_str(t).unwrap() };
        let rule = "[[topic]]\nservices = \"hexmesh/*\"\n";
        let ok = parse(&format!("listen = [\"tcp/0.0.0.0:7447\"]\n{rule}"));
        assert!(ok.validate(&c).is_ok());
        for (bad, key) in [
            (rule.to_string(), "tunnel.listen"),
            (
                format!("listen = [\"0.0.0.0:7447\"]\n{rule}"),
                "tunnel.listen",
            ),
            (
                format!("connect = [\"tcp/host\"]\n{rule}"),
                "tunnel.connect",
            ),
            (
                "listen = [\"tcp/h:1\"]\ntopic = []\n".into(),
                "tunnel.topic",
            ),
        ] {
            let e = parse(&bad).validate(&c).expect_err(&bad).to_string();
            assert!(e.contains(key), "{bad}: {e}");
        }
    }

    #[test]
    fn first_matching_rule_wins() {
        let t: TunnelConfig = toml::from_str(
            r#"
            listen = ["tcp/127.0.0.1:7447"]
            [[topic]]
            services = "hexmesh/robot/state"
            every = 20
            [[topic]]
            services = "hexmesh/*"
            "#,
        )
        .unwrap();
        assert_eq!(t.every_of("hexmesh/robot/state"), Some(20));
        assert_eq!(t.every_of("hexmesh/est/terrain"), Some(1));
        assert_eq!(t.every_of("other/thing"), None);
    }
}
