fn main() {
    let p = std::env::args().nth(1).unwrap();
    let log = halc::record::LogReader::open(&p).unwrap();
    println!("{:?}", log.report());
    let c = log.controller_cycles().unwrap();
    println!("records {}", c.len());
    let zero = c.iter().filter(|r| r.state_seq == 0).count();
    println!(
        "state_seq==0: {zero}; first {:?} last {:?}",
        c.first().map(|r| (r.cycle, r.state_seq)),
        c.last().map(|r| (r.cycle, r.state_seq))
    );
    println!(
        "{:?}",
        log.final_info().map(|f| (f.cycles_written, f.dropped))
    );
}
