#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| livehps_fuzz::pcap(data));
