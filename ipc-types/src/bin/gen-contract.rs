//! Writes the generated contract descriptions: `models/emoe/contract.json` (the Python side
//! reads it) and `ipc-types/include/emoe_contract.h` (C and C++ consumers include it).
fn main() -> std::io::Result<()> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let json = root.join(ipc_types::CONTRACT_JSON_PATH);
    std::fs::write(&json, ipc_types::contract_json())?;
    let header = root.join(ipc_types::C_HEADER_PATH);
    if let Some(dir) = header.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&header, ipc_types::c_header())?;
    println!(
        "wrote {} and {} (contract hash {})",
        json.display(),
        header.display(),
        ipc_types::contract_hash_hex()
    );
    Ok(())
}
