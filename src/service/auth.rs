//! Access control of `/v1`: API keys, and the owner every cloud and job belongs to.
//!
//! With no keys configured the service is open and everything belongs to one anonymous owner
//! (a developer's laptop). With keys, every `/v1` request needs `Authorization: Bearer KEY`;
//! the key's owner id is a hex prefix of its SHA-256, which is all the database ever sees.
//!
//! What a caller may rely on: the presented key is compared with every configured key in
//! constant time (SHA-256 digests, `subtle`), so the answer time says nothing about how close
//! a guess was; a key never reaches a log line, a problem body or the database.

use std::collections::HashMap;
use std::path::Path;

use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

use super::config::ServeArgs;
use super::problem::Problem;
use super::webhooks::sign::SigningKey;
use super::AppState;

/// The owner of what a request creates and may see: `anonymous` when the service is open,
/// else 32 hex digits of the SHA-256 of the caller's key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Owner(pub String);

impl Owner {
    pub const ANONYMOUS: &'static str = "anonymous";

    fn of_digest(d: &[u8; 32]) -> Owner {
        Owner(hex::encode(&d[..16]))
    }
}

/// Handlers take the owner the middleware found; a route without the middleware fails
/// closed (500), never open.
impl<S: Send + Sync> FromRequestParts<S> for Owner {
    type Rejection = Problem;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Owner, Problem> {
        parts
            .extensions
            .get::<Owner>()
            .cloned()
            .ok_or_else(|| Problem::internal("a /v1 route without the access-control middleware"))
    }
}

/// The configured keys, as digests only, and the webhook secrets the keys file gives some
/// of them (by owner).
#[derive(Clone, Default)]
pub struct ApiKeys {
    digests: Vec<[u8; 32]>,
    pub webhook_secrets: HashMap<String, SigningKey>,
}

impl std::fmt::Debug for ApiKeys {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ApiKeys({} keys)", self.digests.len())
    }
}

fn digest(key: &[u8]) -> [u8; 32] {
    Sha256::digest(key).into()
}

impl ApiKeys {
    /// The keys of `--api-keys` and `--api-keys-file` together. An empty or blank key, a key
    /// with whitespace or control characters inside, or a set-but-empty setting is an error
    /// (naming where, never the key), so that a typo cannot leave the service open.
    pub fn load(args: &ServeArgs) -> anyhow::Result<ApiKeys> {
        let mut keys = Vec::new();
        let mut webhook_secrets = HashMap::new();
        let env_set_empty = std::env::var_os("CSSM_API_KEYS").is_some_and(|v| v.is_empty());
        if env_set_empty && args.api_keys.is_none() {
            anyhow::bail!("CSSM_API_KEYS is set but empty; unset it to run without keys");
        }
        if let Some(list) = &args.api_keys {
            for (i, k) in list.0.split(',').enumerate() {
                keys.push(check_key(
                    k.trim(),
                    &format!("--api-keys / CSSM_API_KEYS, key {}", i + 1),
                )?);
            }
        }
        if let Some(path) = &args.api_keys_file {
            let n = keys.len();
            for (key, secret) in read_key_file(path)? {
                if let Some(secret) = secret {
                    webhook_secrets.insert(Owner::of_digest(&digest(key.as_bytes())).0, secret);
                }
                keys.push(key);
            }
            if keys.len() == n {
                anyhow::bail!("the API key file {} holds no key", path.display());
            }
        }
        Ok(ApiKeys {
            digests: keys.iter().map(|k| digest(k.as_bytes())).collect(),
            webhook_secrets,
        })
    }

    /// For tests and embedding: keys given directly.
    pub fn from_keys<'a>(keys: impl IntoIterator<Item = &'a str>) -> ApiKeys {
        ApiKeys {
            digests: keys.into_iter().map(|k| digest(k.as_bytes())).collect(),
            webhook_secrets: HashMap::new(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.digests.is_empty()
    }

    pub fn len(&self) -> usize {
        self.digests.len()
    }

    /// The owner of `presented`, if it is one of the keys. Compares against every key, with
    /// no early exit.
    pub fn owner_of(&self, presented: &[u8]) -> Option<Owner> {
        let d = digest(presented);
        let mut found = subtle::Choice::from(0u8);
        for k in &self.digests {
            found |= k.ct_eq(&d);
        }
        bool::from(found).then(|| Owner::of_digest(&d))
    }
}

fn check_key(k: &str, at: &str) -> anyhow::Result<String> {
    if k.is_empty() {
        anyhow::bail!("{at} is empty or blank");
    }
    if !k.bytes().all(|b| b.is_ascii_graphic()) {
        anyhow::bail!("{at} contains whitespace, control or non-ASCII characters");
    }
    if k.len() < 16 {
        tracing::warn!("{at} is shorter than 16 characters; use long random keys");
    }
    Ok(k.to_string())
}

/// The keys file: one key per line, optionally followed (after whitespace) by
/// `webhook_secret=whsec_…`, the secret that signs that key's webhooks; blank lines and `#`
/// comments are skipped.
fn read_key_file(path: &Path) -> anyhow::Result<Vec<(String, Option<SigningKey>)>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| anyhow::anyhow!("cannot read the API key file {}: {e}", path.display()))?;
    let mut keys = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = format!("the API key file {}, line {}", path.display(), i + 1);
        let mut words = line.split_ascii_whitespace();
        let key = check_key(words.next().unwrap_or(""), &at)?;
        let mut secret = None;
        for w in words {
            match w.split_once('=') {
                Some(("webhook_secret", v)) if secret.is_none() => {
                    secret = Some(SigningKey::parse(v).map_err(|e| anyhow::anyhow!("{at}: {e}"))?);
                }
                Some(("webhook_secret", _)) => {
                    anyhow::bail!("{at}: webhook_secret is given twice")
                }
                _ => anyhow::bail!(
                    "{at}: after the key, only `webhook_secret=whsec_…` may follow (or a `#` comment on a line of its own)"
                ),
            }
        }
        keys.push((key, secret));
    }
    Ok(keys)
}

fn unauthorized(detail: &str) -> Response {
    let mut resp = Problem::new(StatusCode::UNAUTHORIZED, "unauthorized", detail).into_response();
    resp.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        HeaderValue::from_static("Bearer realm=\"cssm\""),
    );
    resp
}

/// The `401`, after a bounded drain of the body (see [`super::limits::drain`]).
async fn refuse(req: Request, detail: &str) -> Response {
    super::limits::drain(req.into_body()).await;
    unauthorized(detail)
}

/// The middleware of `/v1`: finds the caller's owner or answers `401`.
pub async fn require_key(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    let keys = &state.keys;
    if keys.is_empty() {
        req.extensions_mut().insert(Owner(Owner::ANONYMOUS.into()));
        return next.run(req).await;
    }
    let Some(value) = req.headers().get(header::AUTHORIZATION) else {
        return refuse(
            req,
            "this server needs an API key: send Authorization: Bearer KEY",
        )
        .await;
    };
    let token = value.as_bytes();
    let owner = match token.iter().position(|&b| b == b' ') {
        Some(i) if token[..i].eq_ignore_ascii_case(b"bearer") => {
            Ok(keys.owner_of(token[i + 1..].trim_ascii()))
        }
        _ => Err(()),
    };
    match owner {
        Ok(Some(owner)) => {
            req.extensions_mut().insert(owner);
            next.run(req).await
        }
        Ok(None) => refuse(req, "the API key is not valid").await,
        Err(()) => refuse(req, "the Authorization header must be `Bearer KEY`").await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_configured_keys_have_owners_and_owners_differ() {
        let keys = ApiKeys::from_keys(["alpha-key-0123456789", "beta-key-0123456789"]);
        let a = keys.owner_of(b"alpha-key-0123456789").unwrap();
        let b = keys.owner_of(b"beta-key-0123456789").unwrap();
        assert_ne!(a, b);
        assert_eq!(a.0.len(), 32);
        assert!(!a.0.contains("alpha"));
        assert_eq!(keys.owner_of(b"alpha-key-012345678"), None);
        assert_eq!(keys.owner_of(b""), None);
    }

    #[test]
    fn blank_and_spaced_keys_are_refused_naming_where_not_what() {
        let args = |keys: &str| ServeArgs {
            api_keys: Some(super::super::config::Secret(keys.into())),
            ..ServeArgs::default()
        };
        for bad in [
            "a-long-enough-key-1,,b-long-enough-key-2",
            " ",
            "a-long-enough-key-1,",
            "has space-in-the-middle",
        ] {
            let e = ApiKeys::load(&args(bad)).unwrap_err().to_string();
            assert!(e.contains("key"), "{e}");
            assert!(!e.contains("long-enough") && !e.contains("middle"), "{e}");
        }
        let ok = ApiKeys::load(&args(" a-long-enough-key-1 , b-long-enough-key-2")).unwrap();
        assert_eq!(ok.len(), 2);
        assert!(ok.owner_of(b"a-long-enough-key-1").is_some());
    }

    #[test]
    fn the_key_file_skips_blank_lines_and_comments() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        std::fs::write(
            &path,
            "# ops team\n\nfirst-key-0123456789\n  second-key-0123456789  \n# old: third\n",
        )
        .unwrap();
        let args = ServeArgs {
            api_keys_file: Some(path.clone()),
            ..ServeArgs::default()
        };
        let keys = ApiKeys::load(&args).unwrap();
        assert_eq!(keys.len(), 2);
        assert!(keys.owner_of(b"second-key-0123456789").is_some());
        assert!(keys.owner_of(b"# old: third").is_none());
        std::fs::write(&path, "# nothing\n\n").unwrap();
        assert!(ApiKeys::load(&args).is_err());
        std::fs::write(&path, "ok-key-0123456789\nbad key\n").unwrap();
        let e = ApiKeys::load(&args).unwrap_err().to_string();
        assert!(e.contains("line 2") && !e.contains("bad key"), "{e}");
    }

    #[test]
    fn a_key_may_carry_its_webhook_secret() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("keys");
        let secret = "whsec_MDEyMzQ1Njc4OWFiY2RlZjAxMjM0NTY3";
        std::fs::write(
            &path,
            format!("plain-key-0123456789\nsigned-key-0123456789   webhook_secret={secret}\n"),
        )
        .unwrap();
        let args = ServeArgs {
            api_keys_file: Some(path.clone()),
            ..ServeArgs::default()
        };
        let keys = ApiKeys::load(&args).unwrap();
        assert_eq!(keys.len(), 2);
        let signed = keys.owner_of(b"signed-key-0123456789").unwrap();
        let plain = keys.owner_of(b"plain-key-0123456789").unwrap();
        assert_eq!(
            keys.webhook_secrets.get(&signed.0),
            Some(&SigningKey::parse(secret).unwrap())
        );
        assert!(!keys.webhook_secrets.contains_key(&plain.0));
        for bad in [
            "k-0123456789abcdef webhook_secret=plain-text",
            "k-0123456789abcdef colour=red",
            "k-0123456789abcdef webhook_secret=whsec_MDEyMzQ1Njc4OWFiY2RlZjAxMjM0NTY3 webhook_secret=whsec_MDEyMzQ1Njc4OWFiY2RlZjAxMjM0NTY3",
        ] {
            std::fs::write(&path, bad).unwrap();
            let e = ApiKeys::load(&args).unwrap_err().to_string();
            assert!(e.contains("line 1") && !e.contains("plain-text") && !e.contains("MDEy"), "{e}");
        }
    }
}
