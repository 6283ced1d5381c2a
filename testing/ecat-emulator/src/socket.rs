//! The raw socket the drives answer on: the bridge's own ([`halc_ethercat::raw_socket`]), an
//! AF_PACKET socket bound to one interface for EtherType 0x88A4 (needs CAP_NET_RAW).

pub use halc_ethercat::raw_socket::{RawSocket, SocketIoError, SocketOpenError};
