//! Converts a learned detector's weights to half precision (half the file size, for shipping in `assets/models/`):
//! `cargo run --release -p learned --example half_weights -- IN.safetensors OUT.safetensors`.
//! The model config is written beside OUT; copy `IN.detector.json` yourself if it should travel too.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [input, output] = args.as_slice() else {
        return Err("usage: half_weights IN.safetensors OUT.safetensors".into());
    };
    let model = learned::checkpoint::load_weights(std::path::Path::new(input))?;
    learned::checkpoint::save_weights(&model, std::path::Path::new(output), true)?;
    println!("{} parameters → {output} (f16)", model.num_parameters());
    Ok(())
}
