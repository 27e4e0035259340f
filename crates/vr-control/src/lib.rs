//! Control of VR motors (profiles, loops, drives).
