//! `evovis serve`: the HTTP API and dashboard over the results database, until Ctrl-C.

use crate::places::{DbArg, StoreArg};
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ServeArgs {
    /// Where to listen. A non-loopback address needs --token-file.
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    #[command(flatten)]
    db: DbArg,
    #[command(flatten)]
    store: StoreArg,
    /// A file holding the token writes need (16 or more characters). Without it a fresh token
    /// is made and printed.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Reads need the token or a login too: pages, the API, pictures and events (by default
    /// anyone who reaches --bind may read).
    #[arg(long)]
    private: bool,
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    // Creates the SQLite file's folder and the schema, as every other command does.
    drop(args.db.open()?);
    let config = service::Config {
        bind: args.bind,
        db: args.db.location.clone(),
        store: args.store.location.clone(),
        token_file: args.token_file,
        private: args.private,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let server = service::Server::bind(&config).await?;
        let base = format!("http://{}", server.address);
        println!(
            "evovis serve: {base}/ over {}, artifacts in {}",
            config.db, config.store
        );
        println!("  API: {base}/api/v1 (OpenAPI: {base}/api/v1/openapi.json)");
        if server.token_generated {
            println!(
                "  writes need this token (Authorization: Bearer …): {}",
                server.token
            );
        } else {
            println!(
                "  writes need the token in {}",
                config
                    .token_file
                    .as_ref()
                    .map(|p| p.display().to_string())
                    .unwrap_or_default()
            );
        }
        if config.private {
            println!("  private: reads need the token or a login too");
        }
        println!("  in a browser, log in once with this link (it works one time only):");
        println!("  {base}/login?code={}", server.login_code);
        server
            .serve(async {
                let _ = tokio::signal::ctrl_c().await;
            })
            .await
    })
}
