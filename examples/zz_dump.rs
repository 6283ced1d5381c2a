fn main() {
    let path = std::env::args().nth(1).unwrap();
    let r = halc::record::LogReader::open(&path).unwrap();
    for c in r.controller_cycles().unwrap().iter().take(40) {
        println!(
            "{} seq={} q={:.5?} qd={:.5?} tau={:.4?} ua={:.3?} ul={:.3?} upd={:.3?} st={:?}",
            c.cycle,
            c.state_seq,
            &c.q[..2],
            &c.qd[..2],
            &c.tau[..2],
            &c.u_a[..2],
            &c.u_l[..2],
            &c.u_pd[..2],
            c.state_status
        );
    }
}
