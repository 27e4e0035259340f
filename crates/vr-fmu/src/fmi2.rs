//! The FMI 2.0 co-simulation C API over the same model as the FMI 3.0 one (`vrd fmu --fmi-version 2`).
//!
//! `fmi-export` 0.3 exports FMI 3.0 only, so this is written by hand against the standard's
//! `fmi2Functions.h` (FMI 2.0.4): every common and co-simulation function an importer may look up
//! (fmpy binds them all), each guarded so that neither a bad argument nor a panic reaches the host.
//! The model is [`VrFmu`]: the same loading at the end of initialization and the same step
//! (`RunningDrive::step_period` for a drive, RK4 for a plant), so a 2.0 FMU and a 3.0 FMU of one
//! file give the same values. The value references are `vars.rs`'s; only Real variables exist.
//!
//! What is not supported returns `fmi2Error` with a log message: FMU state get/set and
//! serialization, directional derivatives, input derivatives, asynchronous steps.

#![allow(unsafe_code, clippy::missing_safety_doc)]

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use fmi_export::fmi3::Model;

use crate::{vars, VrFmu};

type Status = c_int;
const OK: Status = 0;
const DISCARD: Status = 2;
const ERROR: Status = 3;
const FATAL: Status = 4;
const CO_SIMULATION: c_int = 1;
/// `fmi2StatusKind::fmi2LastSuccessfulTime`, `fmi2Terminated`.
const LAST_SUCCESSFUL_TIME: c_int = 2;
const TERMINATED: c_int = 3;

type Logger = unsafe extern "C" fn(*mut c_void, *const c_char, Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    logger: Option<Logger>,
    allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(*mut c_void, Status)>,
    component_environment: *mut c_void,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Mode {
    Instantiated,
    Initialization,
    Step,
    Terminated,
}

struct Instance {
    model: VrFmu,
    name: CString,
    logger: Option<Logger>,
    env: *mut c_void,
    resources: PathBuf,
    start_time: f64,
    time: f64,
    mode: Mode,
}

fn fresh_model() -> VrFmu {
    let mut m = VrFmu::default();
    m.set_start_values();
    m
}

impl Instance {
    fn log(&self, status: Status, message: &str) {
        let category: &CStr = if status >= ERROR { c"logStatusError" } else { c"logAll" };
        if let Some(log) = self.logger {
            let msg = CString::new(message.replace('\0', " ")).unwrap_or_default();
            // SAFETY: the host's logger, called as fmi2Functions.h declares it, with a "%s" format
            // and one NUL-terminated string argument.
            unsafe {
                log(self.env, self.name.as_ptr(), status, category.as_ptr(), c"%s".as_ptr(), msg.as_ptr());
            }
        }
        if status >= ERROR {
            eprintln!("vr_fmu: {message}");
        }
    }

    fn fail(&self, message: &str) -> Status {
        self.log(ERROR, message);
        ERROR
    }

    fn expect(&self, what: &str, modes: &[Mode]) -> Result<(), Status> {
        if modes.contains(&self.mode) {
            Ok(())
        } else {
            Err(self.fail(&format!("{what}: not allowed in {:?} mode", self.mode)))
        }
    }
}

/// Run `f` on the instance behind `c`, a panic turned into `fmi2Fatal`.
unsafe fn with(c: *mut c_void, f: impl FnOnce(&mut Instance) -> Status) -> Status {
    if c.is_null() {
        return ERROR;
    }
    // SAFETY: `c` is a pointer `fmi2Instantiate` returned (the host's contract), not yet freed.
    let inst = unsafe { &mut *(c as *mut Instance) };
    match catch_unwind(AssertUnwindSafe(|| f(inst))) {
        Ok(s) => s,
        Err(_) => {
            let _ = catch_unwind(AssertUnwindSafe(|| inst.log(FATAL, "internal error (a panic)")));
            FATAL
        }
    }
}

/// `n` elements at `p` (an empty slice for `n == 0`); `None` for a null pointer with `n > 0`.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: the host passes `n` elements at `p`.
        Some(unsafe { std::slice::from_raw_parts(p, n) })
    }
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: the host passes room for `n` elements at `p`.
        Some(unsafe { std::slice::from_raw_parts_mut(p, n) })
    }
}

unsafe fn string(p: *const c_char) -> Option<String> {
    if p.is_null() {
        None
    } else {
        // SAFETY: a NUL-terminated string from the host.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned())
    }
}

/// The folder of a `file:` URI (`file:///a/b`, `file://localhost/a/b`, `file:/a/b`), percent-decoded.
fn uri_to_path(uri: &str) -> Option<PathBuf> {
    let rest = uri.strip_prefix("file://").map(|r| r.strip_prefix("localhost").unwrap_or(r));
    let rest = rest.or_else(|| uri.strip_prefix("file:"))?;
    if !rest.starts_with('/') {
        return None;
    }
    let b = rest.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            if i + 2 >= b.len() {
                return None;
            }
            let hex = std::str::from_utf8(&b[i + 1..i + 3]).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    Some(PathBuf::from(String::from_utf8(out).ok()?))
}

#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: *mut c_void,
    _logging_on: c_int,
    _n_categories: usize,
    _categories: *const *const c_char,
) -> Status {
    // Errors are always logged; there is nothing more to log.
    unsafe { with(c, |_| OK) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    _logging_on: c_int,
) -> *mut c_void {
    let r = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: the host's strings and callback table (each may be null).
        let (name, guid, location) = unsafe { (string(instance_name), string(guid), string(resource_location)) };
        let (logger, env) = if functions.is_null() {
            (None, std::ptr::null_mut())
        } else {
            // SAFETY: a `fmi2CallbackFunctions` the host owns for the instance's lifetime.
            let f = unsafe { &*functions };
            (f.logger, f.component_environment)
        };
        let name = name.unwrap_or_default();
        let mut inst = Instance {
            model: fresh_model(),
            name: CString::new(name.replace('\0', " ")).unwrap_or_default(),
            logger,
            env,
            resources: PathBuf::new(),
            start_time: 0.0,
            time: 0.0,
            mode: Mode::Instantiated,
        };
        if fmu_type != CO_SIMULATION {
            inst.fail(&format!("fmuType {fmu_type}: this FMU is co-simulation only (fmi2CoSimulation = 1)"));
            return std::ptr::null_mut();
        }
        if guid.as_deref() != Some(vars::INSTANTIATION_TOKEN) {
            inst.fail(&format!("GUID {guid:?}: this library's is {:?}", vars::INSTANTIATION_TOKEN));
            return std::ptr::null_mut();
        }
        match location.as_deref().and_then(uri_to_path) {
            Some(p) => {
                inst.model.fill_starts(&p);
                inst.resources = p;
            }
            None => {
                inst.fail(&format!(
                    "fmuResourceLocation {location:?}: a file: URI of the FMU's resources folder is needed"
                ));
                return std::ptr::null_mut();
            }
        }
        Box::into_raw(Box::new(inst)) as *mut c_void
    }));
    r.unwrap_or(std::ptr::null_mut())
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if !c.is_null() {
        // SAFETY: a pointer `fmi2Instantiate` made with `Box::into_raw`, freed once (the host's contract).
        let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(c as *mut Instance) })));
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start_time: f64,
    _stop_time_defined: c_int,
    _stop_time: f64,
) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2SetupExperiment", &[Mode::Instantiated]) {
                return s;
            }
            if !start_time.is_finite() {
                return i.fail(&format!("startTime = {start_time}: a finite time is allowed"));
            }
            i.start_time = start_time;
            i.time = start_time;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2EnterInitializationMode", &[Mode::Instantiated]) {
                return s;
            }
            i.mode = Mode::Initialization;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2ExitInitializationMode", &[Mode::Initialization]) {
                return s;
            }
            i.model.start_time = i.start_time;
            let resources = i.resources.clone();
            match i.model.load(&resources) {
                Ok(()) => {
                    i.mode = Mode::Step;
                    OK
                }
                Err(m) => i.fail(&m),
            }
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Terminate(c: *mut c_void) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2Terminate", &[Mode::Step]) {
                return s;
            }
            i.mode = Mode::Terminated;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2Reset(c: *mut c_void) -> Status {
    unsafe {
        with(c, |i| {
            i.model = fresh_model();
            let resources = i.resources.clone();
            i.model.fill_starts(&resources);
            i.start_time = 0.0;
            i.time = 0.0;
            i.mode = Mode::Instantiated;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *mut f64) -> Status {
    unsafe {
        with(c, |i| {
            let (Some(vr), Some(value)) = (slice(vr, nvr), slice_mut(value, nvr)) else {
                return i.fail("fmi2GetReal: a null array");
            };
            for (r, v) in vr.iter().zip(value.iter_mut()) {
                match i.model.real_mut(*r) {
                    Some(x) => *v = *x,
                    None => return i.fail(&format!("fmi2GetReal: no Real variable has value reference {r}")),
                }
            }
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetReal(c: *mut c_void, vr: *const c_uint, nvr: usize, value: *const f64) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2SetReal", &[Mode::Instantiated, Mode::Initialization, Mode::Step]) {
                return s;
            }
            let (Some(vr), Some(value)) = (slice(vr, nvr), slice(value, nvr)) else {
                return i.fail("fmi2SetReal: a null array");
            };
            for (r, v) in vr.iter().zip(value) {
                if (vars::VR_OUTPUTS.0..=vars::VR_OUTPUTS.1).contains(r) {
                    return i.fail(&format!("fmi2SetReal: value reference {r} is an output"));
                }
                if *r == vars::VR_INITIAL_POSITION && i.mode == Mode::Step {
                    return i.fail(
                        "fmi2SetReal: initial_position is a fixed parameter, set before the end of initialization",
                    );
                }
                match i.model.real_mut(*r) {
                    Some(x) => *x = *v,
                    None => return i.fail(&format!("fmi2SetReal: no Real variable has value reference {r}")),
                }
            }
            OK
        })
    }
}

/// Integer, Boolean and String variables: there are none.
fn none_of(i: &Instance, what: &str, nvr: usize) -> Status {
    if nvr == 0 {
        OK
    } else {
        i.fail(&format!("{what}: this FMU has Real variables only"))
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetInteger(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2GetInteger", nvr)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBoolean(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *mut c_int) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2GetBoolean", nvr)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetString(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *mut *const c_char,
) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2GetString", nvr)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetInteger(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *const c_int) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2SetInteger", nvr)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetBoolean(c: *mut c_void, _vr: *const c_uint, nvr: usize, _v: *const c_int) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2SetBoolean", nvr)) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetString(
    c: *mut c_void,
    _vr: *const c_uint,
    nvr: usize,
    _v: *const *const c_char,
) -> Status {
    unsafe { with(c, |i| none_of(i, "fmi2SetString", nvr)) }
}

fn unsupported(i: &Instance, what: &str) -> Status {
    i.fail(&format!("{what}: not supported by this FMU (its model description says so)"))
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, _s: *mut *mut c_void) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2GetFMUstate")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, _s: *mut c_void) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2SetFMUstate")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: *mut c_void, _s: *mut *mut c_void) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2FreeFMUstate")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(c: *mut c_void, _s: *mut c_void, _size: *mut usize) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2SerializedFMUstateSize")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SerializeFMUstate(c: *mut c_void, _s: *mut c_void, _b: *mut c_char, _n: usize) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2SerializeFMUstate")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: *mut c_void,
    _b: *const c_char,
    _n: usize,
    _s: *mut *mut c_void,
) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2DeSerializeFMUstate")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: *mut c_void,
    _u: *const c_uint,
    _nu: usize,
    _k: *const c_uint,
    _nk: usize,
    _dk: *const f64,
    _du: *mut f64,
) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2GetDirectionalDerivative")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _v: *const f64,
) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2SetRealInputDerivatives")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _nvr: usize,
    _order: *const c_int,
    _v: *mut f64,
) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2GetRealOutputDerivatives")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2DoStep(
    c: *mut c_void,
    current_communication_point: f64,
    communication_step_size: f64,
    _no_set_fmu_state_prior: c_int,
) -> Status {
    unsafe {
        with(c, |i| {
            if let Err(s) = i.expect("fmi2DoStep", &[Mode::Step]) {
                return s;
            }
            if !(communication_step_size.is_finite() && communication_step_size >= 0.0) {
                return i.fail(&format!(
                    "communication step {communication_step_size}: a non-negative finite time is allowed"
                ));
            }
            if !current_communication_point.is_finite() {
                return i.fail(&format!("communication point {current_communication_point}: a finite time is allowed"));
            }
            let elapsed = current_communication_point - i.start_time;
            match i.model.step(elapsed, communication_step_size) {
                Ok(()) => {
                    i.time = current_communication_point + communication_step_size;
                    OK
                }
                Err(m) => i.fail(&m),
            }
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2CancelStep(c: *mut c_void) -> Status {
    unsafe { with(c, |i| unsupported(i, "fmi2CancelStep (steps are never asynchronous)")) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: *mut c_void, _s: c_int, _value: *mut Status) -> Status {
    // No step is ever pending.
    unsafe { with(c, |_| DISCARD) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: *mut c_void, s: c_int, value: *mut f64) -> Status {
    unsafe {
        with(c, |i| {
            if s != LAST_SUCCESSFUL_TIME || value.is_null() {
                return DISCARD;
            }
            // SAFETY: the host's `fmi2Real*`, checked non-null.
            *value = i.time;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetIntegerStatus(c: *mut c_void, _s: c_int, _value: *mut c_int) -> Status {
    unsafe { with(c, |_| DISCARD) }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(c: *mut c_void, s: c_int, value: *mut c_int) -> Status {
    unsafe {
        with(c, |_| {
            if s != TERMINATED || value.is_null() {
                return DISCARD;
            }
            // SAFETY: the host's `fmi2Boolean*`, checked non-null.
            *value = 0;
            OK
        })
    }
}

#[no_mangle]
pub unsafe extern "C" fn fmi2GetStringStatus(c: *mut c_void, _s: c_int, _value: *mut *const c_char) -> Status {
    unsafe { with(c, |_| DISCARD) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resource_uris_become_paths() {
        assert_eq!(uri_to_path("file:///tmp/a%20b/resources"), Some(PathBuf::from("/tmp/a b/resources")));
        assert_eq!(uri_to_path("file://localhost/x/y"), Some(PathBuf::from("/x/y")));
        assert_eq!(uri_to_path("file:/x/y/"), Some(PathBuf::from("/x/y/")));
        assert_eq!(uri_to_path("http://x/y"), None);
        assert_eq!(uri_to_path("file:///bad%zz"), None);
        assert_eq!(uri_to_path("file:///cut%2"), None);
    }

    /// The 2.0 layer end to end without a host: a missing GUID or a model-exchange request gives no
    /// instance; a bad call order and an output set are errors, never a crash.
    #[test]
    fn instantiation_and_call_order() {
        let name = c"t";
        let guid = CString::new(vars::INSTANTIATION_TOKEN).unwrap();
        let loc = c"file:///nonexistent/resources";
        unsafe {
            assert!(fmi2Instantiate(name.as_ptr(), 0, guid.as_ptr(), loc.as_ptr(), std::ptr::null(), 0, 0).is_null());
            assert!(fmi2Instantiate(name.as_ptr(), 1, c"x".as_ptr(), loc.as_ptr(), std::ptr::null(), 0, 0).is_null());
            let c = fmi2Instantiate(name.as_ptr(), 1, guid.as_ptr(), loc.as_ptr(), std::ptr::null(), 0, 0);
            assert!(!c.is_null());
            assert_eq!(fmi2DoStep(c, 0.0, 1e-3, 1), ERROR, "a step before initialization");
            let vr = [vars::VR_TORQUE];
            assert_eq!(fmi2SetReal(c, vr.as_ptr(), 1, [1.0].as_ptr()), ERROR, "an output set");
            let vr = [vars::VR_BUS_VOLTAGE];
            assert_eq!(fmi2SetReal(c, vr.as_ptr(), 1, [42.0].as_ptr()), OK);
            let mut v = [0.0];
            assert_eq!(fmi2GetReal(c, vr.as_ptr(), 1, v.as_mut_ptr()), OK);
            assert_eq!(v[0], 42.0);
            assert_eq!(fmi2GetReal(c, [999].as_ptr(), 1, v.as_mut_ptr()), ERROR);
            assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), OK);
            assert_eq!(fmi2EnterInitializationMode(c), OK);
            // No resources there: the loading fails with an error, not a crash.
            assert_eq!(fmi2ExitInitializationMode(c), ERROR);
            assert_eq!(fmi2Reset(c), OK);
            fmi2FreeInstance(c);
            assert_eq!(fmi2DoStep(std::ptr::null_mut(), 0.0, 1e-3, 1), ERROR);
        }
    }
}
