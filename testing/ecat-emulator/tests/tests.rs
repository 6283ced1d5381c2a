//! End-to-end tests: the emulator binary on one end of a veth pair in a network namespace,
//! ethercrab as the MainDevice on the other. They need root (ip netns, veth, AF_PACKET) and
//! print a SKIP line and pass without it.

mod ring;
mod support;
