//! A host's TLS files, checked before anything runs (`posewatch check`): what the other
//! hosts' handshakes and access control would refuse is said here, with what to do. It
//! needs no zenoh: a one-machine build checks a graph of several hosts too.

/// A PEM file as read: where it is, for what is said about it, and its bytes.
pub struct Pem<'a> {
    pub path: &'a std::path::Path,
    pub bytes: &'a [u8],
}

/// A host's certificate must name the host (the other hosts' access control knows it by
/// that name), be issued by the graph's authority (or no host would take it), and be the
/// certificate of the key beside it (or no handshake would succeed).
pub fn check_certificate(ca: Pem, cert: Pem, key: Pem, host: &str) -> Result<(), String> {
    let pem = |f: &Pem| {
        x509_parser::pem::parse_x509_pem(f.bytes)
            .map(|(_, pem)| pem)
            .map_err(|e| format!("{}: not a PEM certificate: {e}", f.path.display()))
    };
    let (ca_pem, cert_pem) = (pem(&ca)?, pem(&cert)?);
    let not_x509 = |p: &std::path::Path, e: x509_parser::nom::Err<x509_parser::error::X509Error>| {
        format!("{}: not an X.509 certificate: {e}", p.display())
    };
    let authority = ca_pem.parse_x509().map_err(|e| not_x509(ca.path, e))?;
    let c = cert_pem.parse_x509().map_err(|e| not_x509(cert.path, e))?;
    if c.version() != x509_parser::x509::X509Version::V3 {
        return Err(format!("{}: an X.509 {} certificate, which TLS refuses: sign it with `-extfile ext.cnf` (basicConstraints=CA:FALSE, extendedKeyUsage=serverAuth,clientAuth), as the recipe in docs/field-guide.md does", cert.path.display(), c.version()));
    }
    let name = c.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok()).unwrap_or("");
    if name != host {
        return Err(format!("{}: the certificate names `{name}`, but it is host `{host}`'s: make it with the common name {host} (CN={host})", cert.path.display()));
    }
    if c.issuer().as_raw() != authority.subject().as_raw() {
        return Err(format!(
            "{}: issued by {}, not by the authority {} ({}): sign it with that authority's key",
            cert.path.display(),
            c.issuer(),
            authority.subject(),
            ca.path.display()
        ));
    }
    check_key(&cert_pem.contents, cert.path, key)
}

/// Whether `key` is the private key of the certificate (DER) `cert`, as rustls, which
/// zenoh's TLS is made of, would load and use it.
fn check_key(cert: &[u8], cert_path: &std::path::Path, key: Pem) -> Result<(), String> {
    use rustls::pki_types::{pem::PemObject, CertificateDer, PrivateKeyDer};
    let der = PrivateKeyDer::from_pem_slice(key.bytes).map_err(|e| {
        format!("{}: not a PEM private key ({e:?}): give the .key file made with the certificate", key.path.display())
    })?;
    let signer = rustls::crypto::ring::sign::any_supported_type(&der).map_err(|e| {
        format!("{}: a private key TLS cannot use ({e}): make an EC P-256, RSA or Ed25519 key", key.path.display())
    })?;
    match rustls::sign::CertifiedKey::new(vec![CertificateDer::from(cert.to_vec())], signer).keys_match() {
        Err(rustls::Error::InconsistentKeys(rustls::InconsistentKeys::KeyMismatch)) => Err(format!(
            "{}: not the key of the certificate {}: give the .key file made with it (`openssl req -newkey` wrote both)",
            key.path.display(),
            cert_path.display()
        )),
        Err(rustls::Error::InconsistentKeys(rustls::InconsistentKeys::Unknown)) | Ok(()) => Ok(()),
        Err(e) => Err(format!("{}: TLS cannot use this certificate ({e})", cert_path.display())),
    }
}
