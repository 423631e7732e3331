//! What a client sees when it sends a server more than it takes in, and how long it
//! waits: `cargo run --release -p polycbf-server --example oversized -- ENDPOINT MIB...`
//! sends, for each MIB, a map write of that many mebibytes (spaces, as JSON) to
//! `polycbf/admin/maps/oversized` on the server at ENDPOINT, with a 10 s timeout, then
//! asks for `polycbf/status`; it prints what came back to each and when.
//!
//! Run a release `polycbf-server` apart, to read its memory (`VmHWM` in
//! `/proc/PID/status`) before and after.

use std::time::{Duration, Instant};

use polycbf_proto::{version_attachment, ConnectArgs, ErrorReply, Format, Keys};
use zenoh::bytes::Encoding;

/// What came back to one get, and after how long.
async fn ask(session: &zenoh::Session, key: &str, payload: Option<Vec<u8>>) -> String {
    let start = Instant::now();
    let mut get = session
        .get(key)
        .timeout(Duration::from_secs(10))
        .encoding(Encoding::from(Format::Json.encoding()))
        .attachment(version_attachment());
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let outcome = match get.await {
        Err(e) => format!("the get failed: {e}"),
        Ok(replies) => match replies.recv_async().await {
            Err(_) => "no reply".to_string(),
            Ok(reply) => match reply.result() {
                Ok(sample) => format!("a reply of {} bytes", sample.payload().len()),
                Err(err) => {
                    let bytes = err.payload().to_bytes();
                    match Format::Json.decode_reply::<ErrorReply>(&bytes) {
                        Ok(e) => format!("error {}: {}", e.error.code, e.error.message),
                        Err(_) => {
                            format!("a Zenoh error reply {:?}", String::from_utf8_lossy(&bytes))
                        }
                    }
                }
            },
        },
    };
    format!("{outcome} after {:.2} s", start.elapsed().as_secs_f64())
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let endpoint = args
        .next()
        .ok_or_else(|| anyhow::anyhow!("usage: oversized ENDPOINT MIB..."))?;
    let sizes: Vec<f64> = args.map(|a| a.parse()).collect::<Result<_, _>>()?;
    let config = ConnectArgs::connect_to(&endpoint).to_config()?;
    let session = zenoh::open(config)
        .await
        .map_err(|e| anyhow::anyhow!("opening Zenoh: {e}"))?;
    let keys = Keys::default();
    println!(
        "status first: {}",
        ask(&session, &keys.status(), None).await
    );
    for mib in sizes {
        let bytes = (mib * 1024.0 * 1024.0) as usize;
        let payload = vec![b' '; bytes];
        let write = ask(&session, &keys.map_write("oversized"), Some(payload)).await;
        println!("{mib} MiB ({bytes} bytes): {write}");
        println!(
            "  then status: {}",
            ask(&session, &keys.status(), None).await
        );
    }
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing Zenoh: {e}"))?;
    Ok(())
}
