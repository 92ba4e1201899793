use demcal_rigs::flodex::config::FlodexConfig;
use demcal_rigs::ring_shear::config::RingShearConfig;
fn main() {
    let dir = std::env::args().nth(1).unwrap();
    let mut names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    names.sort();
    for p in names {
        let text = std::fs::read_to_string(&p).unwrap();
        let t: toml::Table = text.parse().unwrap();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        if t["type"].as_str() == Some("ring_shear") {
            match RingShearConfig::from_table(&t) {
                Ok(c) => println!("{name}: {:?}\n  {:?}", c, c.resolve()),
                Err(e) => println!("{name}: ERR {e}"),
            }
        } else {
            match FlodexConfig::from_table(&t) {
                Ok(c) => println!("{name}: {:?}\n  {:?}\n  {:?} {:?}", c, c.resolve(), c.disks(demcal_rigs::flodex::config::Mode::Index), c.disks(demcal_rigs::flodex::config::Mode::Curve)),
                Err(e) => println!("{name}: ERR {e}"),
            }
        }
    }
}
