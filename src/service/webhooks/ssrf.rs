//! No request forgery through `callback_url`: a callback host must resolve only to public
//! addresses. Loopback, private, shared (CGNAT), link-local, unique-local, site-local,
//! unspecified, multicast, broadcast, documentation and reserved ranges are refused, in IPv4
//! and IPv6, including IPv4 addresses carried inside IPv6 ones (v4-mapped `::ffff:a.b.c.d`,
//! v4-compatible `::a.b.c.d`, NAT64 `64:ff9b::/96`, 6to4 `2002::/16`).
//!
//! The check runs when a job is created and again at every delivery attempt: the delivery
//! client resolves names through [`GuardedResolver`], so the addresses it checks are the ones
//! it connects to (no window for DNS rebinding between a check and the connection), and an IP
//! literal is checked before the request. `--allow-private-callbacks` turns the rule off (for
//! receivers on the same host or network, and the tests).

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;

/// How long a name may take to resolve.
pub const RESOLVE_TIMEOUT: Duration = Duration::from_secs(5);

/// Why an address may not be called, or `None` for a public one.
pub fn forbidden(ip: IpAddr) -> Option<&'static str> {
    match ip {
        IpAddr::V4(v4) => forbidden_v4(v4),
        IpAddr::V6(v6) => forbidden_v6(v6),
    }
}

fn forbidden_v4(ip: Ipv4Addr) -> Option<&'static str> {
    let [a, b, c, _] = ip.octets();
    Some(match (a, b, c) {
        (0, _, _) => "unspecified",
        (127, _, _) => "loopback",
        (10, _, _) | (192, 168, _) => "private",
        (172, 16..=31, _) => "private",
        (100, 64..=127, _) => "shared (carrier-grade NAT)",
        (169, 254, _) => "link-local",
        (192, 0, 0) => "reserved (IETF protocol assignments)",
        (192, 0, 2) | (198, 51, 100) | (203, 0, 113) => "documentation",
        (198, 18..=19, _) => "reserved (benchmarking)",
        (224..=239, _, _) => "multicast",
        (240..=255, _, _) => "reserved (or broadcast)",
        _ => return None,
    })
}

fn forbidden_v6(ip: Ipv6Addr) -> Option<&'static str> {
    if ip.is_unspecified() {
        return Some("unspecified");
    }
    if ip.is_loopback() {
        return Some("loopback");
    }
    let s = ip.segments();
    let embedded =
        |hi: u16, lo: u16| Ipv4Addr::new((hi >> 8) as u8, hi as u8, (lo >> 8) as u8, lo as u8);
    // ::ffff:a.b.c.d (mapped) and ::a.b.c.d (compatible, deprecated)
    if s[..5] == [0; 5] && (s[5] == 0xffff || s[5] == 0) {
        return forbidden_v4(embedded(s[6], s[7]));
    }
    // NAT64, well-known prefix
    if s[..6] == [0x64, 0xff9b, 0, 0, 0, 0] {
        return forbidden_v4(embedded(s[6], s[7]));
    }
    // 6to4: the IPv4 address in bits 16..48
    if s[0] == 0x2002 {
        return forbidden_v4(embedded(s[1], s[2]));
    }
    Some(match s[0] {
        x if x & 0xfe00 == 0xfc00 => "unique-local",
        x if x & 0xffc0 == 0xfe80 => "link-local",
        x if x & 0xffc0 == 0xfec0 => "site-local",
        x if x & 0xff00 == 0xff00 => "multicast",
        0x2001 if s[1] == 0x0db8 => "documentation",
        0x64 if s[1] == 0xff9b && s[2] == 1 => "private (local-use NAT64)",
        0x100 if s[1..4] == [0, 0, 0] => "reserved (discard-only)",
        _ => return None,
    })
}

/// A refused callback host: the address and the range it is in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    pub host: String,
    pub ip: IpAddr,
    pub range: &'static str,
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.host == self.ip.to_string()
            || self.host.trim_matches(['[', ']']) == self.ip.to_string()
        {
            write!(f, "{} is a {} address", self.ip, self.range)
        } else {
            write!(
                f,
                "{} resolves to {}, a {} address",
                self.host, self.ip, self.range
            )
        }
    }
}

impl std::error::Error for Refused {}

/// The first forbidden address among `addrs`, unless private callbacks are allowed. A host
/// with one public and one private address is refused: the connection could use either.
pub fn check(host: &str, addrs: &[SocketAddr], allow_private: bool) -> Result<(), Refused> {
    if allow_private {
        return Ok(());
    }
    for a in addrs {
        if let Some(range) = forbidden(a.ip()) {
            return Err(Refused {
                host: host.to_string(),
                ip: a.ip(),
                range,
            });
        }
    }
    Ok(())
}

/// Resolves `host` (a name or an IP literal, brackets allowed) within [`RESOLVE_TIMEOUT`].
pub async fn resolve(host: &str, port: u16) -> std::io::Result<Vec<SocketAddr>> {
    let bare = host.trim_start_matches('[').trim_end_matches(']');
    if let Ok(ip) = bare.parse::<IpAddr>() {
        return Ok(vec![SocketAddr::new(ip, port)]);
    }
    let found = tokio::time::timeout(RESOLVE_TIMEOUT, tokio::net::lookup_host((bare, port)))
        .await
        .map_err(|_| {
            std::io::Error::new(std::io::ErrorKind::TimedOut, "name resolution timed out")
        })??;
    let addrs: Vec<SocketAddr> = found.collect();
    if addrs.is_empty() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::NotFound,
            "the name has no addresses",
        ));
    }
    Ok(addrs)
}

/// The delivery client's resolver: the system's, with [`check`] on every answer.
#[derive(Debug, Clone, Copy)]
pub struct GuardedResolver {
    pub allow_private: bool,
}

impl reqwest::dns::Resolve for GuardedResolver {
    fn resolve(&self, name: reqwest::dns::Name) -> reqwest::dns::Resolving {
        let allow = self.allow_private;
        let host = name.as_str().to_string();
        Box::pin(async move {
            let addrs = resolve(&host, 0).await?;
            check(&host, &addrs, allow)?;
            Ok(Box::new(addrs.into_iter()) as reqwest::dns::Addrs)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn internal_ranges_are_refused_and_public_ones_pass() {
        for bad in [
            "127.0.0.1",
            "127.1.2.3",
            "10.0.0.1",
            "172.16.0.1",
            "172.31.255.255",
            "192.168.1.1",
            "169.254.169.254",
            "100.64.0.1",
            "0.0.0.0",
            "224.0.0.1",
            "255.255.255.255",
            "198.18.0.1",
            "::1",
            "::",
            "fe80::1",
            "fc00::1",
            "fd12:3456::1",
            "fec0::1",
            "ff02::1",
            "::ffff:127.0.0.1",
            "::ffff:10.1.2.3",
            "::ffff:169.254.169.254",
            "::127.0.0.1",
            "64:ff9b::a00:1",
            "2002:7f00:1::",
            "2002:c0a8:101::1",
            "2001:db8::1",
        ] {
            let ip: IpAddr = bad.parse().unwrap();
            assert!(forbidden(ip).is_some(), "{bad} must be refused");
        }
        for good in [
            "1.1.1.1",
            "8.8.8.8",
            "172.32.0.1",
            "100.128.0.1",
            "192.169.0.1",
            "2606:4700:4700::1111",
            "::ffff:8.8.8.8",
            "64:ff9b::808:808",
            "2002:808:808::1",
        ] {
            let ip: IpAddr = good.parse().unwrap();
            assert_eq!(forbidden(ip), None, "{good} is public");
        }
    }

    #[test]
    fn one_private_address_refuses_the_host_unless_allowed() {
        let addrs: Vec<SocketAddr> = vec![
            "8.8.8.8:443".parse().unwrap(),
            "10.0.0.2:443".parse().unwrap(),
        ];
        let e = check("mixed.example", &addrs, false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "mixed.example resolves to 10.0.0.2, a private address"
        );
        assert!(check("mixed.example", &addrs, true).is_ok());
        assert!(check("public.example", &addrs[..1], false).is_ok());
        let e = check("127.0.0.1", &["127.0.0.1:80".parse().unwrap()], false).unwrap_err();
        assert_eq!(e.to_string(), "127.0.0.1 is a loopback address");
    }

    #[tokio::test]
    async fn localhost_resolves_to_loopback_and_is_refused() {
        let addrs = resolve("localhost", 80).await.unwrap();
        assert!(check("localhost", &addrs, false).is_err());
        assert_eq!(
            resolve("[::1]", 8080).await.unwrap(),
            vec!["[::1]:8080".parse().unwrap()]
        );
    }
}
