use halc::config::{Config, Overrides};
use halc::experiment::Experiment;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dur: f64 = args[1].parse().unwrap();
    let path = std::path::PathBuf::from(&args[2]);
    let cfg = Config::paper_default().with_overrides(&Overrides { controller: None, duration_s: Some(dur) }).unwrap();
    let e = Experiment::new(&cfg).unwrap();
    let t = std::time::Instant::now();
    let log = halc::report::write_sim_log(&e, &path).unwrap();
    eprintln!("write {:?} cycles {}", t.elapsed(), log.outcome.cycles);
    let t = std::time::Instant::now();
    let r = halc::report::report_log(&path).unwrap();
    eprintln!("report {:?}", t.elapsed());
    let t = std::time::Instant::now();
    let files = halc::plot::plot_log(&path, &halc::plot::default_out_dir(&path)).unwrap();
    eprintln!("plot {:?} {:?}", t.elapsed(), files);
    println!("{r}");
    for w in r.warnings() { eprintln!("warning: {w}"); }
}
