//! A light HTTP/1 client on one keep-alive connection (hyper, no TLS), for loopback only.

use std::net::SocketAddr;

use http_body_util::{BodyExt, Full};
use hyper::body::Bytes;
use hyper::client::conn::http1::SendRequest;
use hyper_util::rt::TokioIo;
use tokio::net::TcpStream;

/// One connection to the server; [`Http::request`] reconnects once if the server closed it.
pub struct Http {
    addr: SocketAddr,
    sender: SendRequest<Full<Bytes>>,
}

/// A failed request (connection refused, reset, malformed answer).
pub type Error = Box<dyn std::error::Error + Send + Sync>;

impl Http {
    /// Connects and completes the HTTP/1 handshake.
    pub async fn connect(addr: SocketAddr) -> Result<Http, Error> {
        let stream = TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        let (sender, conn) = hyper::client::conn::http1::handshake(TokioIo::new(stream)).await?;
        tokio::spawn(conn);
        Ok(Http { addr, sender })
    }

    /// `GET path` → (status, body).
    pub async fn get(&mut self, path: &str) -> Result<(u16, Bytes), Error> {
        self.request("GET", path, &[], Bytes::new()).await
    }

    /// `POST path` with a JSON body → (status, body).
    pub async fn post_json(&mut self, path: &str, body: Bytes) -> Result<(u16, Bytes), Error> {
        self.request("POST", path, &[("content-type", facedit_proto::JSON)], body).await
    }

    /// Any request → (status, body), on the kept connection (a fresh one if it was closed).
    pub async fn request(&mut self, method: &str, path: &str, headers: &[(&str, &str)], body: Bytes)
        -> Result<(u16, Bytes), Error>
    {
        if self.sender.ready().await.is_err() {
            *self = Http::connect(self.addr).await?;
        }
        let mut req = hyper::Request::builder().method(method).uri(path).header("host", self.addr.to_string());
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let res = self.sender.send_request(req.body(Full::new(body))?).await?;
        let status = res.status().as_u16();
        Ok((status, res.into_body().collect().await?.to_bytes()))
    }
}
