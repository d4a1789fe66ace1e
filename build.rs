//! Generates the variable table's Rust side from modelDescription/variables.toml,
//! the single hand-written description of the FMU interface.

fn main() {
    let path = "modelDescription/variables.toml";
    println!("cargo:rerun-if-changed={path}");
    let text = std::fs::read_to_string(path).expect("read modelDescription/variables.toml");
    let table = match fmu_codegen::VariableTable::parse(&text) {
        Ok(t) => t,
        Err(e) => panic!("modelDescription/variables.toml: {e}"),
    };
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::write(out.join("variables.rs"), table.rust_source()).unwrap();
}
