//! A TCP forwarder that steps the latency of one direction of a link.

/// A TCP forwarder on loopback between an operator site and a remote site
/// that adds a latency step to one direction: from `step_after` on, what the
/// client (the operator) sends reaches the server (the remote) `step` later.
/// The kernel here has no netem; this delays the bytes on the wire, outside
/// the sites' own receive paths.
#[derive(Debug)]
pub struct LatencyStepProxy {
    pub port: u16,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl LatencyStepProxy {
    pub fn start(
        upstream: u16,
        step_after: std::time::Duration,
        step: std::time::Duration,
    ) -> Self {
        use std::io::{Read, Write};
        use std::sync::atomic::{AtomicBool, Ordering};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("proxy bind");
        let port = listener.local_addr().unwrap().port();
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let stop_accept = stop.clone();
        let t0 = std::time::Instant::now();
        std::thread::spawn(move || {
            for client in listener.incoming() {
                if stop_accept.load(Ordering::Relaxed) {
                    return;
                }
                let Ok(client) = client else { continue };
                let Ok(server) = std::net::TcpStream::connect(("127.0.0.1", upstream)) else {
                    continue;
                };
                let _ = client.set_nodelay(true);
                let _ = server.set_nodelay(true);
                // Server → client: as is.
                let (mut sr, mut cw) = (server.try_clone().unwrap(), client.try_clone().unwrap());
                std::thread::spawn(move || {
                    let mut buf = [0u8; 65536];
                    while let Ok(n) = sr.read(&mut buf) {
                        if n == 0 || cw.write_all(&buf[..n]).is_err() {
                            break;
                        }
                    }
                    let _ = cw.shutdown(std::net::Shutdown::Both);
                });
                // Client → server: through a queue that holds each chunk until it is due.
                let (tx, rx) = std::sync::mpsc::channel::<(std::time::Instant, Vec<u8>)>();
                let mut cr = client;
                std::thread::spawn(move || {
                    let mut buf = [0u8; 65536];
                    while let Ok(n) = cr.read(&mut buf) {
                        if n == 0 {
                            break;
                        }
                        let now = std::time::Instant::now();
                        let delay = if now - t0 >= step_after {
                            step
                        } else {
                            std::time::Duration::ZERO
                        };
                        if tx.send((now + delay, buf[..n].to_vec())).is_err() {
                            break;
                        }
                    }
                });
                let mut sw = server;
                std::thread::spawn(move || {
                    while let Ok((due, bytes)) = rx.recv() {
                        let now = std::time::Instant::now();
                        if due > now {
                            std::thread::sleep(due - now);
                        }
                        if sw.write_all(&bytes).is_err() {
                            break;
                        }
                    }
                    let _ = sw.shutdown(std::net::Shutdown::Both);
                });
            }
        });
        Self { port, stop }
    }
}

impl Drop for LatencyStepProxy {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        // Wake the accept loop so it sees the flag.
        let _ = std::net::TcpStream::connect(("127.0.0.1", self.port));
    }
}
