//! The artifact store: where the files a job makes (its steps' MCAP recordings) go, so that
//! workers on many machines share nothing but the database and this store; reports' charts and
//! detectors' Rust exports go there too, named in the database, for everyone who shares it.
//!
//! A store is named by a location: a folder (`runs`, the default, or `file:///abs/path`),
//! `memory://` (one process, for tests), or `s3://bucket/prefix` (the usual `AWS_*`
//! environment variables, `AWS_ENDPOINT_URL` for an S3 API that is not Amazon's, and
//! `AWS_ALLOW_HTTP=true` for one on plain HTTP). All of them go through `object_store`.
//!
//! Objects are content-addressed: a key is the kind's folder and the SHA-256 of the bytes
//! (`recordings/3f/3fa9….mcap`), so writing the same bytes twice writes one object, a retried
//! write cannot leave two versions, and a reader can check what it got against the hash the
//! database records. A job puts an object *before* the database step that names it commits,
//! so the database never names a missing object; a put that fails leaves at most an object
//! nothing names. Transient errors of S3 (connection refused, 5xx, timeouts) are retried with
//! exponential backoff for up to [`RETRY_SECS`]; a store that stays down fails the attempt,
//! which the queue retries later.

use bytes::Bytes;
use db::Artifact;
use object_store::{ObjectStore, ObjectStoreExt};
use sha2::{Digest, Sha256};
use std::ops::Range;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// How long one operation on S3 is retried, by default, before the attempt fails.
pub const RETRY_SECS: u64 = 20;

/// How a store is opened beyond its location.
#[derive(Clone, Debug)]
pub struct StoreOptions {
    /// How long an S3 operation is retried before it fails.
    pub retry: Duration,
    /// S3 settings over the `AWS_*` environment variables, by `object_store`'s names
    /// (`aws_endpoint`, `aws_access_key_id`, …): what a test or an embedder sets in process.
    pub s3: Vec<(String, String)>,
}

impl Default for StoreOptions {
    fn default() -> Self {
        StoreOptions {
            retry: Duration::from_secs(RETRY_SECS),
            s3: Vec::new(),
        }
    }
}

/// What kind of file an artifact is: its key's folder, extension and media type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArtifactKind {
    /// A step's MCAP recording.
    Recording,
    /// A report's chart (PNG).
    Chart,
    /// A detector exported as Rust.
    Export,
    /// A file a scene's own MJCF reads (a mesh, a texture), put in at submit.
    SceneFile,
}

impl ArtifactKind {
    fn folder(self) -> &'static str {
        match self {
            ArtifactKind::Recording => "recordings",
            ArtifactKind::Chart => "charts",
            ArtifactKind::Export => "exports",
            ArtifactKind::SceneFile => "scene-files",
        }
    }
    fn extension(self) -> &'static str {
        match self {
            ArtifactKind::Recording => "mcap",
            ArtifactKind::Chart => "png",
            ArtifactKind::Export => "rs",
            ArtifactKind::SceneFile => "bin",
        }
    }
    pub fn media_type(self) -> &'static str {
        match self {
            ArtifactKind::Recording => "application/octet-stream",
            ArtifactKind::Chart => "image/png",
            ArtifactKind::Export => "text/x-rust",
            ArtifactKind::SceneFile => "application/octet-stream",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("store `{location}`: {problem}")]
    Location { location: String, problem: String },
    #[error("store `{location}`: cannot open it")]
    Open {
        location: String,
        #[source]
        source: object_store::Error,
    },
    #[error("store `{location}`: cannot write `{key}`")]
    Put {
        location: String,
        key: String,
        #[source]
        source: object_store::Error,
    },
    #[error("store `{location}`: cannot read `{key}`")]
    Get {
        location: String,
        key: String,
        #[source]
        source: object_store::Error,
    },
    #[error("store `{location}` has no object `{key}`")]
    Missing { location: String, key: String },
    /// The S3 API refused the request for its time (`RequestTimeTooSkewed`): this machine's
    /// clock is off, and every request it signs will be refused until the clock is set right.
    #[error(
        "store `{location}` refused `{key}` for this machine's clock: S3 refuses a request \
         signed more than 15 minutes off its own time, so set this machine's clock right (NTP)"
    )]
    ClockSkew { location: String, key: String },
    #[error(
        "store `{location}`: `{key}` has SHA-256 {found}, but the database recorded {expected}"
    )]
    Corrupt {
        location: String,
        key: String,
        expected: String,
        found: String,
    },
}

/// Whether the store refused a request for the time it was signed at (the S3 error code is in
/// the response's body, which `object_store` keeps in its message).
fn refused_for_clock(e: &object_store::Error) -> bool {
    let mut source: Option<&dyn std::error::Error> = Some(e);
    while let Some(s) = source {
        if s.to_string().contains("RequestTimeTooSkewed") {
            return true;
        }
        source = s.source();
    }
    false
}

/// The SHA-256 of some bytes, as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The key content-addressed bytes of a kind get.
pub fn key_of(kind: ArtifactKind, sha256: &str) -> String {
    format!(
        "{}/{}/{sha256}.{}",
        kind.folder(),
        &sha256[..2],
        kind.extension()
    )
}

/// An open artifact store.
pub struct Store {
    objects: Arc<dyn ObjectStore>,
    /// Where in the store this evovis keeps its keys (`s3://bucket/PREFIX`).
    prefix: object_store::path::Path,
    location: String,
    /// The runtime the blocking methods drive (made on first use; never used by the async ones,
    /// so a store opened by the service stays on the service's runtime).
    runtime: OnceLock<tokio::runtime::Runtime>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("location", &self.location)
            .finish()
    }
}

impl Store {
    /// Opens the store at `location` (a folder is created if it is not there).
    pub fn open(location: &str) -> Result<Store, StoreError> {
        Store::open_with(location, &StoreOptions::default())
    }

    /// [`Store::open`], with options.
    pub fn open_with(location: &str, options: &StoreOptions) -> Result<Store, StoreError> {
        let bad = |problem: String| StoreError::Location {
            location: location.to_string(),
            problem,
        };
        let opened = |source| StoreError::Open {
            location: location.to_string(),
            source,
        };
        let (objects, prefix): (Arc<dyn ObjectStore>, String) =
            if let Some(rest) = location.strip_prefix("s3://") {
                let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
                if bucket.is_empty() {
                    return Err(bad("no bucket (write s3://BUCKET/PREFIX)".into()));
                }
                let retry = object_store::RetryConfig {
                    backoff: object_store::BackoffConfig {
                        init_backoff: Duration::from_millis(100),
                        max_backoff: Duration::from_secs(2),
                        base: 2.0,
                    },
                    max_retries: 1000,
                    retry_timeout: options.retry,
                };
                // Buckets as paths, not subdomains (the default), so an endpoint override
                // (moto, s3s, MinIO) works. A fresh connection per request: s3s-fs (the tests'
                // S3) left a reused connection hanging (seen here); a step writes one object,
                // so the cost is one handshake per step.
                let mut builder = object_store::aws::AmazonS3Builder::new()
                    .with_bucket_name(bucket)
                    .with_retry(retry)
                    .with_client_options(
                        object_store::ClientOptions::new()
                            .with_connect_timeout(Duration::from_secs(5))
                            .with_timeout(Duration::from_secs(60))
                            .with_pool_max_idle_per_host(0),
                    );
                // Then the usual AWS_* variables, and the caller's settings over them (set one
                // by one, so the client options above stay).
                let from_env = std::env::vars()
                    .filter(|(k, _)| k.starts_with("AWS_"))
                    .filter_map(|(k, v)| Some((k.to_ascii_lowercase().parse().ok()?, v)));
                for (key, value) in from_env {
                    builder = builder.with_config(key, value);
                }
                for (key, value) in &options.s3 {
                    let key = key
                        .parse()
                        .map_err(|_| bad(format!("`{key}` is not an S3 setting")))?;
                    builder = builder.with_config(key, value);
                }
                (
                    Arc::new(builder.build().map_err(opened)?),
                    prefix.to_string(),
                )
            } else if location == "memory://" {
                (
                    Arc::new(object_store::memory::InMemory::new()),
                    String::new(),
                )
            } else if location.contains("://") && !location.starts_with("file://") {
                return Err(bad(
                "not a store location: use a folder, file:///PATH, memory:// or s3://BUCKET/PREFIX"
                    .into(),
            ));
            } else {
                let folder = location.strip_prefix("file://").unwrap_or(location);
                std::fs::create_dir_all(folder)
                    .map_err(|e| bad(format!("cannot create the folder: {e}")))?;
                let folder = std::fs::canonicalize(folder)
                    .map_err(|e| bad(format!("cannot find the folder: {e}")))?;
                // fsync'd before `put` returns, as S3's put is durable: the row naming the
                // object commits only after it, so a crash cannot leave a row without its file.
                let local = object_store::local::LocalFileSystem::new_with_prefix(folder)
                    .map_err(opened)?
                    .with_fsync(true);
                (Arc::new(local), String::new())
            };
        Ok(Store {
            objects,
            prefix: object_store::path::Path::from(prefix),
            location: location.to_string(),
            runtime: OnceLock::new(),
        })
    }

    /// The location the store was opened at (it carries no credentials: those come from the
    /// environment).
    pub fn location(&self) -> &str {
        &self.location
    }

    fn path(&self, key: &str) -> object_store::path::Path {
        let mut path = self.prefix.clone();
        for part in key.split('/') {
            path = path.join(part);
        }
        path
    }

    fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.runtime
            .get_or_init(|| {
                tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .expect("a tokio runtime for the store")
            })
            .block_on(f)
    }

    /// Puts `bytes` under their content's key and says what the database should record.
    pub async fn put_async(
        &self,
        kind: ArtifactKind,
        bytes: Vec<u8>,
    ) -> Result<Artifact, StoreError> {
        let sha256 = sha256_hex(&bytes);
        let key = key_of(kind, &sha256);
        let size = bytes.len() as i64;
        self.objects
            .put(&self.path(&key), Bytes::from(bytes).into())
            .await
            .map_err(|source| {
                if refused_for_clock(&source) {
                    StoreError::ClockSkew {
                        location: self.location.clone(),
                        key: key.clone(),
                    }
                } else {
                    StoreError::Put {
                        location: self.location.clone(),
                        key: key.clone(),
                        source,
                    }
                }
            })?;
        Ok(Artifact {
            key,
            sha256,
            bytes: size,
            media_type: kind.media_type().into(),
        })
    }

    /// [`Store::put_async`], blocking (not on a runtime's thread).
    pub fn put(&self, kind: ArtifactKind, bytes: Vec<u8>) -> Result<Artifact, StoreError> {
        self.block_on(self.put_async(kind, bytes))
    }

    fn get_error(&self, key: &str, source: object_store::Error) -> StoreError {
        match source {
            object_store::Error::NotFound { .. } => StoreError::Missing {
                location: self.location.clone(),
                key: key.to_string(),
            },
            source if refused_for_clock(&source) => StoreError::ClockSkew {
                location: self.location.clone(),
                key: key.to_string(),
            },
            source => StoreError::Get {
                location: self.location.clone(),
                key: key.to_string(),
                source,
            },
        }
    }

    /// An artifact's bytes, checked against the hash the database recorded.
    pub async fn get_async(&self, artifact: &Artifact) -> Result<Bytes, StoreError> {
        let key = &artifact.key;
        let bytes = self
            .objects
            .get(&self.path(key))
            .await
            .map_err(|e| self.get_error(key, e))?
            .bytes()
            .await
            .map_err(|e| self.get_error(key, e))?;
        let found = sha256_hex(&bytes);
        if found != artifact.sha256 {
            return Err(StoreError::Corrupt {
                location: self.location.clone(),
                key: key.clone(),
                expected: artifact.sha256.clone(),
                found,
            });
        }
        Ok(bytes)
    }

    /// [`Store::get_async`], blocking.
    pub fn get(&self, artifact: &Artifact) -> Result<Bytes, StoreError> {
        self.block_on(self.get_async(artifact))
    }

    /// Bytes `range` of the object under `key` (for HTTP Range; not checked against the hash).
    pub async fn range_async(&self, key: &str, range: Range<u64>) -> Result<Bytes, StoreError> {
        self.objects
            .get_range(&self.path(key), range)
            .await
            .map_err(|e| self.get_error(key, e))
    }
}
