//! Without dartpy the API returns a typed error that says how to fix it. The check runs
//! in a child process (the interpreter state is per process) with `TOG_PYTHON_VENV`
//! pointing at a venv that does not exist.

use std::process::Command;

#[test]
fn missing_dartpy_is_a_typed_error_that_says_how_to_fix_it() {
    let out = Command::new(std::env::current_exe().expect("test binary path"))
        .args([
            "--ignored",
            "--exact",
            "child_reports_missing_dartpy",
            "--nocapture",
        ])
        .env("TOG_PYTHON_VENV", "/nonexistent/tog-venv")
        .env_remove("TOG_REQUIRE_DART")
        .output()
        .expect("runs the child test");
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed:\n{text}");
    assert!(
        text.contains("1 passed"),
        "the child test did not run:\n{text}"
    );
}

/// Run only by the test above, in a process whose TOG_PYTHON_VENV points nowhere.
#[test]
#[ignore = "runs in a child process of missing_dartpy_is_a_typed_error_that_says_how_to_fix_it"]
fn child_reports_missing_dartpy() {
    let err = tog_sim::dart_info().expect_err("no dartpy in a venv that does not exist");
    assert!(matches!(err, tog_core::Error::Backend { .. }), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("dartpy is not importable"), "{msg}");
    assert!(msg.contains("/nonexistent/tog-venv"), "{msg}");
    assert!(msg.contains("scripts/setup-python.sh"), "{msg}");
    // and tests that need DART skip (TOG_REQUIRE_DART is unset here)
    assert!(!tog_sim::dart_or_skip("child"));
    // the scene API reports the same error instead of panicking
    let settle = tog_sim::generate_settled(0, &tog_sim::ClutterParams::default());
    assert!(matches!(settle, Err(tog_core::Error::Backend { .. })));
}
