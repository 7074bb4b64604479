//! What the bridge can be reached by, and which timestamps are a sender's: the rules that
//! decide whether a command from the network may be taken at all (docs/realtime.md,
//! "Securing the bridge"; docs/ipc-contract.md, "Time across hosts"). Pure.

/// Whether a Zenoh endpoint (`proto/address[#config]`) can be reached only from this host:
/// a Unix socket, or an IP listener on a loopback address (127.0.0.0/8, ::1, localhost).
pub fn endpoint_is_local(endpoint: &str) -> bool {
    let locator = endpoint.split(['#', '?']).next().unwrap_or("");
    let Some((proto, address)) = locator.split_once('/') else {
        return false;
    };
    if proto.starts_with("unixsock") || proto == "unixpipe" {
        return true;
    }
    let host = match address.rsplit_once(':') {
        Some((h, _port)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => address,
    };
    host == "localhost" || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Whether an endpoint's link is encrypted and authenticated by certificate (TLS, or QUIC
/// which is TLS).
pub fn endpoint_is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/") || endpoint.starts_with("quic/")
}

/// How the bridge's Zenoh session can be reached: what the exposure rule looks at.
#[derive(Clone, Debug, Default)]
pub struct Exposure {
    /// The endpoints the session listens on.
    pub listen: Vec<String>,
    /// The endpoints it connects to: a router or peer there forwards whatever reaches
    /// it, from hosts the bridge cannot see.
    pub connect: Vec<String>,
    /// Multicast scouting is on: peers found on the network connect to the session.
    pub scouting: bool,
    /// Zenoh authentication is configured (user-password or public keys).
    pub auth: bool,
}

/// The rule for taking commands from the network: with `--accept-commands`, every path a
/// command can arrive by must be vouched for. A listener another host can reach must be
/// TLS; a `--connect` endpoint must be TLS (a router or peer there may take samples from
/// any host, and the bridge cannot know its exposure, loopback included); multicast
/// scouting must be off. Otherwise Zenoh authentication must be configured, or
/// `--insecure` must say that an open path is meant. The error names the path.
pub fn check_exposure(e: &Exposure, accept: bool, insecure: bool) -> Result<(), String> {
    if !accept || e.auth || insecure {
        return Ok(());
    }
    let ways_out = "any host that reaches it could move the robot. Use tls/... with a \
                    certificate, configure Zenoh authentication in --zenoh-config, or say \
                    --insecure (docs/realtime.md, \"Securing the bridge\")";
    if let Some(l) = e
        .listen
        .iter()
        .find(|l| !endpoint_is_local(l) && !endpoint_is_tls(l))
    {
        return Err(format!("--accept-commands on {l}: {ways_out}"));
    }
    if let Some(c) = e.connect.iter().find(|c| !endpoint_is_tls(c)) {
        return Err(format!(
            "--accept-commands with --connect {c}: the router or peer there forwards commands \
             from wherever it is reached, which the bridge cannot know; {ways_out}"
        ));
    }
    if e.scouting {
        return Err(format!(
            "--accept-commands with multicast scouting on: peers found on the network \
             connect to the bridge; turn scouting/multicast off, or {ways_out}"
        ));
    }
    Ok(())
}

/// Whether a sample's Zenoh timestamp, made by the clock `stamp`, is its sender's own:
/// not one this session's clock `own` added on arrival (with timestamping on, Zenoh stamps
/// a sample that comes without one), nor one a router of `routers` (those the session is
/// connected to) added on its way. Only a sender's stamp says how old a command is; a
/// stamp added by a router further away cannot be told from the sender's.
pub fn stamped_by_sender<Id: PartialEq>(stamp: &Id, own: &Id, routers: &[Id]) -> bool {
    stamp != own && !routers.contains(stamp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_and_unix_socket_endpoints_count_as_local() {
        for local in [
            "tcp/127.0.0.1:7447",
            "tcp/127.0.1.2:7447",
            "udp/[::1]:7447",
            "tcp/localhost:7447",
            "unixsock-stream//tmp/z.sock",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(endpoint_is_local(local), "{local}");
        }
        for open in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:7447",
            "tcp/192.168.1.2:7447",
            "tls/10.0.0.1:7447",
            "tcp",
        ] {
            assert!(!endpoint_is_local(open), "{open}");
        }
    }

    #[test]
    fn commands_on_an_open_listener_need_tls_authentication_or_insecure() {
        let listen = |l: &str| Exposure {
            listen: vec![l.to_string()],
            ..Exposure::default()
        };
        let open = listen("tcp/0.0.0.0:7447");
        let e = check_exposure(&open, true, false).unwrap_err();
        assert!(e.contains("tcp/0.0.0.0:7447") && e.contains("--insecure"), "{e}");
        assert!(check_exposure(&open, false, false).is_ok(), "telemetry only");
        let auth = Exposure {
            auth: true,
            ..open.clone()
        };
        assert!(check_exposure(&auth, true, false).is_ok(), "authentication");
        assert!(check_exposure(&open, true, true).is_ok(), "--insecure");
        assert!(check_exposure(&listen("tls/0.0.0.0:7447"), true, false).is_ok());
        assert!(check_exposure(&listen("tcp/127.0.0.1:7447"), true, false).is_ok());
    }

    /// A connected router's exposure is unknown, on loopback too (a router there may
    /// listen on every interface), and scouting lets any peer on the network in.
    #[test]
    fn commands_through_a_connected_router_or_scouting_need_tls_authentication_or_insecure() {
        for endpoint in ["tcp/127.0.0.1:7447", "tcp/10.0.0.2:7447", "udp/[::1]:7447"] {
            let via = Exposure {
                connect: vec![endpoint.to_string()],
                ..Exposure::default()
            };
            let e = check_exposure(&via, true, false).unwrap_err();
            assert!(e.contains(endpoint) && e.contains("--insecure"), "{e}");
            assert!(check_exposure(&via, true, true).is_ok(), "--insecure");
            assert!(check_exposure(&via, false, false).is_ok(), "telemetry only");
            let auth = Exposure { auth: true, ..via };
            assert!(check_exposure(&auth, true, false).is_ok(), "authentication");
        }
        let tls = Exposure {
            connect: vec!["tls/10.0.0.2:7447".to_string()],
            ..Exposure::default()
        };
        assert!(check_exposure(&tls, true, false).is_ok());
        let scouting = Exposure {
            scouting: true,
            ..Exposure::default()
        };
        let e = check_exposure(&scouting, true, false).unwrap_err();
        assert!(e.contains("scouting"), "{e}");
        assert!(check_exposure(&Exposure::default(), true, false).is_ok());
    }

    #[test]
    fn a_stamp_made_on_arrival_or_by_a_connected_router_is_not_the_senders() {
        let (own, router, sender) = (1u8, 2u8, 3u8);
        assert!(stamped_by_sender(&sender, &own, &[router]));
        assert!(!stamped_by_sender(&own, &own, &[router]), "stamped on arrival");
        assert!(
            !stamped_by_sender(&router, &own, &[router]),
            "stamped by the router"
        );
        assert!(stamped_by_sender(&sender, &own, &[]));
    }
}
