//! The Standard Webhooks signature (symmetric scheme, `v1`): HMAC-SHA256 over
//! `{webhook-id}.{webhook-timestamp}.{body}` with the owner's secret, sent as
//! `webhook-signature: v1,<base64 of the MAC>`.
//!
//! Secrets are written as Standard Webhooks presents them: `whsec_` followed by the standard
//! base64 (padding optional) of 24 to 64 random bytes; the MAC key is the decoded bytes.
//! Anything else is refused when the server starts, so that a receiver using a Standard
//! Webhooks library with the same `whsec_…` string always agrees with the sender.

use base64::engine::general_purpose::{STANDARD, STANDARD_NO_PAD};
use base64::Engine;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// The prefix of a serialized secret.
pub const PREFIX: &str = "whsec_";
/// Bounds of the decoded key, in bytes (the specification: 192 to 512 bits).
pub const MIN_KEY_BYTES: usize = 24;
pub const MAX_KEY_BYTES: usize = 64;

/// A webhook signing key (the decoded bytes of a `whsec_` secret). Its `Debug` is redacted.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(Vec<u8>);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey([redacted])")
    }
}

impl SigningKey {
    /// Parses `whsec_<base64>`; the error says what is wrong, never the secret.
    pub fn parse(text: &str) -> Result<SigningKey, String> {
        let hint = "a webhook secret is `whsec_` and the base64 of 24 to 64 random bytes, e.g. `echo whsec_$(openssl rand -base64 32)`";
        let Some(b64) = text.trim().strip_prefix(PREFIX) else {
            return Err(format!(
                "the webhook secret does not start with `{PREFIX}`; {hint}"
            ));
        };
        let bytes = STANDARD
            .decode(b64)
            .or_else(|_| STANDARD_NO_PAD.decode(b64))
            .map_err(|_| format!("the webhook secret after `{PREFIX}` is not base64; {hint}"))?;
        if !(MIN_KEY_BYTES..=MAX_KEY_BYTES).contains(&bytes.len()) {
            return Err(format!(
                "the webhook secret decodes to {} bytes, not {MIN_KEY_BYTES} to {MAX_KEY_BYTES}; {hint}",
                bytes.len()
            ));
        }
        Ok(SigningKey(bytes))
    }

    /// The `webhook-signature` value of one attempt: `v1,<base64 HMAC-SHA256>`.
    pub fn sign(&self, id: &str, timestamp: i64, body: &[u8]) -> String {
        let mut mac = Hmac::<Sha256>::new_from_slice(&self.0).expect("HMAC takes any key length");
        mac.update(id.as_bytes());
        mac.update(b".");
        mac.update(timestamp.to_string().as_bytes());
        mac.update(b".");
        mac.update(body);
        format!("v1,{}", STANDARD.encode(mac.finalize().into_bytes()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_need_the_prefix_base64_and_a_sane_length() {
        let good = format!("whsec_{}", STANDARD.encode([7u8; 32]));
        assert!(SigningKey::parse(&good).is_ok());
        assert!(SigningKey::parse(good.trim_end_matches('=')).is_ok());
        for bad in [
            STANDARD.encode([7u8; 32]),
            "whsec_".to_string(),
            "whsec_not base64!".to_string(),
            format!("whsec_{}", STANDARD.encode([7u8; 16])),
            format!("whsec_{}", STANDARD.encode([7u8; 65])),
        ] {
            let e = SigningKey::parse(&bad).unwrap_err();
            assert!(e.contains("whsec_"), "{e}");
            assert!(
                !e.contains("BwcH"),
                "the error must not echo the secret: {e}"
            );
        }
        assert_eq!(
            format!("{:?}", SigningKey::parse(&good).unwrap()),
            "SigningKey([redacted])"
        );
    }

    /// The MAC covers id, timestamp and body, each change gives another signature, and the
    /// format is `v1,` and 44 base64 characters (32 bytes).
    #[test]
    fn signatures_cover_id_timestamp_and_body() {
        let k = SigningKey::parse(&format!("whsec_{}", STANDARD.encode([1u8; 24]))).unwrap();
        let s = k.sign("msg_1", 1_700_000_000, b"{}");
        assert!(s.starts_with("v1,") && s.len() == 3 + 44, "{s}");
        assert_eq!(s, k.sign("msg_1", 1_700_000_000, b"{}"));
        assert_ne!(s, k.sign("msg_2", 1_700_000_000, b"{}"));
        assert_ne!(s, k.sign("msg_1", 1_700_000_001, b"{}"));
        assert_ne!(s, k.sign("msg_1", 1_700_000_000, b"{ }"));
    }
}
