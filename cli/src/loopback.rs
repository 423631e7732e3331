//! Free endpoints on 127.0.0.1 for the sessions a process listens on itself (the
//! embedded server, the echo baseline).

use anyhow::Context;

/// `tcp/127.0.0.1:PORT` with a port that was free a moment ago.
pub fn free_endpoint() -> anyhow::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .context("finding a free port")?
        .local_addr()?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}
