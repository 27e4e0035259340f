//! Every example runs (CI builds them; this runs them).

#[path = "../../examples/custom_motor.rs"]
mod custom_motor;
#[path = "../../examples/depend_as_library.rs"]
mod depend_as_library;
#[allow(dead_code)] // its main() reads the command line; the test calls run()
#[path = "../../examples/drive_from_ron.rs"]
mod drive_from_ron;

#[test]
fn depend_as_library_runs() {
    depend_as_library::main().unwrap();
}

#[test]
fn custom_motor_runs() {
    custom_motor::main().unwrap();
}

#[test]
fn drive_from_ron_runs() {
    drive_from_ron::run(&drive_from_ron::default_file()).unwrap();
}
