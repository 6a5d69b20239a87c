fn main() {
    println!("sesc: under construction");
}
