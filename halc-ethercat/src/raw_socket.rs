//! An AF_PACKET raw socket bound to one interface for EtherType 0x88A4 (Linux only, needs
//! CAP_NET_RAW): the bridge's link to its ring, and the emulated drives' in the test rig.
//! Non-blocking: [`RawSocket::wait`] bounds every wait.

/// The EtherCAT EtherType.
pub const ETHERTYPE_ETHERCAT: u16 = 0x88A4;
use std::ffi::CString;
use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

/// Opening the socket failed.
#[derive(Debug, thiserror::Error)]
pub enum SocketOpenError {
    /// The interface name has a NUL byte.
    #[error("interface name {0:?} is not a valid C string")]
    BadName(String),
    /// No such interface.
    #[error("no network interface named {name:?}")]
    NoInterface {
        /// The name.
        name: String,
        /// From if_nametoindex.
        #[source]
        source: io::Error,
    },
    /// socket(2) failed (not root / no CAP_NET_RAW?).
    #[error("cannot open an AF_PACKET socket (needs CAP_NET_RAW)")]
    Socket(#[source] io::Error),
    /// bind(2) failed.
    #[error("cannot bind the raw socket to {name:?}")]
    Bind {
        /// The name.
        name: String,
        /// From bind.
        #[source]
        source: io::Error,
    },
}

/// Sending or receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum SocketIoError {
    /// poll(2) failed.
    #[error("poll on the raw socket failed")]
    Poll(#[source] io::Error),
    /// recvfrom(2) failed.
    #[error("receiving from the raw socket failed")]
    Receive(#[source] io::Error),
    /// send(2) failed or sent part of the frame.
    #[error("sending a {len} byte frame failed")]
    Send {
        /// Frame length.
        len: usize,
        /// From send.
        #[source]
        source: io::Error,
    },
}

/// The raw socket.
#[derive(Debug)]
pub struct RawSocket {
    fd: OwnedFd,
}

impl RawSocket {
    /// Opens and binds the socket to `interface`.
    pub fn open(interface: &str) -> Result<Self, SocketOpenError> {
        let name =
            CString::new(interface).map_err(|_| SocketOpenError::BadName(interface.to_string()))?;
        // SAFETY: `name` is a valid NUL-terminated string that outlives the call.
        let index = unsafe { libc::if_nametoindex(name.as_ptr()) };
        if index == 0 {
            return Err(SocketOpenError::NoInterface {
                name: interface.to_string(),
                source: io::Error::last_os_error(),
            });
        }
        let protocol = ETHERTYPE_ETHERCAT.to_be();
        // SAFETY: plain syscall with constant arguments; the result is checked.
        let raw = unsafe {
            libc::socket(
                libc::AF_PACKET,
                libc::SOCK_RAW | libc::SOCK_CLOEXEC,
                i32::from(protocol),
            )
        };
        if raw < 0 {
            return Err(SocketOpenError::Socket(io::Error::last_os_error()));
        }
        // SAFETY: `raw` is a fresh descriptor we own; OwnedFd closes it on every path.
        let fd = unsafe { OwnedFd::from_raw_fd(raw) };
        // SAFETY: sockaddr_ll is plain old data; all-zero is a valid value.
        let mut addr: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        addr.sll_family = libc::AF_PACKET as u16;
        addr.sll_protocol = protocol;
        addr.sll_ifindex = index as i32;
        // SAFETY: `addr` is a valid sockaddr_ll and the length passed is its size.
        let rc = unsafe {
            libc::bind(
                fd.as_raw_fd(),
                (&addr as *const libc::sockaddr_ll).cast(),
                std::mem::size_of::<libc::sockaddr_ll>() as u32,
            )
        };
        if rc < 0 {
            return Err(SocketOpenError::Bind {
                name: interface.to_string(),
                source: io::Error::last_os_error(),
            });
        }
        // Frames we send ourselves are not to be seen again (Linux >= 4.20; older kernels
        // report them as PACKET_OUTGOING, which `receive` drops too).
        let one: libc::c_int = 1;
        // SAFETY: `one` is a c_int living across the call; the option takes a c_int. Failure
        // is harmless (see above), so the result is ignored.
        unsafe {
            libc::setsockopt(
                fd.as_raw_fd(),
                libc::SOL_PACKET,
                libc::PACKET_IGNORE_OUTGOING,
                (&one as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as u32,
            );
        }
        Ok(Self { fd })
    }

    /// Waits up to `timeout` for the socket (or `also`, e.g. stdin) to become readable.
    /// Returns `(socket readable, also readable)`.
    pub fn wait(
        &self,
        also: Option<RawFd>,
        timeout: Duration,
    ) -> Result<(bool, bool), SocketIoError> {
        let mut fds = [
            libc::pollfd {
                fd: self.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: also.unwrap_or(-1),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i64::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: `fds` is a valid array of 2 pollfd and `ts` a valid timespec for the duration
        // of the call; a negative fd is ignored; a null signal mask keeps the current one.
        let rc = unsafe { libc::ppoll(fds.as_mut_ptr(), 2, &ts, std::ptr::null()) };
        if rc < 0 {
            let e = io::Error::last_os_error();
            if e.kind() == io::ErrorKind::Interrupted {
                return Ok((false, false));
            }
            return Err(SocketIoError::Poll(e));
        }
        let ready =
            |p: &libc::pollfd| p.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0;
        Ok((ready(&fds[0]), also.is_some() && ready(&fds[1])))
    }

    /// Receives one frame into `buf` without blocking. `None` when nothing is waiting or the
    /// frame is one this socket sent.
    pub fn receive(&self, buf: &mut [u8]) -> Result<Option<usize>, SocketIoError> {
        // SAFETY: sockaddr_ll is plain old data; all-zero is a valid value.
        let mut from: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        let mut from_len = std::mem::size_of::<libc::sockaddr_ll>() as libc::socklen_t;
        // SAFETY: `buf` is valid for `buf.len()` bytes, `from`/`from_len` describe a writable
        // sockaddr_ll; all live across the call.
        let n = unsafe {
            libc::recvfrom(
                self.fd.as_raw_fd(),
                buf.as_mut_ptr().cast(),
                buf.len(),
                libc::MSG_DONTWAIT,
                (&mut from as *mut libc::sockaddr_ll).cast(),
                &mut from_len,
            )
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(None),
                _ => Err(SocketIoError::Receive(e)),
            };
        }
        if from.sll_pkttype == libc::PACKET_OUTGOING {
            return Ok(None);
        }
        Ok(Some(n as usize))
    }

    /// Sends one frame.
    pub fn send(&self, frame: &[u8]) -> Result<(), SocketIoError> {
        // SAFETY: `frame` is valid for `frame.len()` bytes across the call.
        let n = unsafe { libc::send(self.fd.as_raw_fd(), frame.as_ptr().cast(), frame.len(), 0) };
        if n < 0 {
            return Err(SocketIoError::Send {
                len: frame.len(),
                source: io::Error::last_os_error(),
            });
        }
        if n as usize != frame.len() {
            return Err(SocketIoError::Send {
                len: frame.len(),
                source: io::Error::new(io::ErrorKind::WriteZero, format!("sent {n} bytes")),
            });
        }
        Ok(())
    }
}
