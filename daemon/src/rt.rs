//! Real-time set-up of the loop thread: SCHED_FIFO, memory locked, pinned to a
//! CPU, /dev/cpu_dma_latency held at 0, stack pre-faulted. Each step says what
//! it got; without the privilege the loop runs as SCHED_OTHER and says so (or
//! refuses, with `--require-rt`).

use std::fs::File;
use std::io::Write;

/// What the real-time set-up achieved, step by step (printed and in the report).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct RtStatus {
    /// SCHED_FIFO priority, or `None` when the loop runs as SCHED_OTHER.
    pub fifo_priority: Option<u8>,
    pub memory_locked: bool,
    pub pinned_cpu: Option<usize>,
    pub dma_latency_held: bool,
    /// The kernel's preemption model (`kernel_preemption`): it bounds how long
    /// another process's system call can hold the loop's CPU.
    pub kernel_preemption: String,
    /// Why each step that failed did.
    pub problems: Vec<String>,
}

impl RtStatus {
    pub fn is_realtime(&self) -> bool {
        self.fifo_priority.is_some()
    }

    pub fn summary(&self) -> String {
        let mut s = match self.fifo_priority {
            Some(p) => format!("SCHED_FIFO {p}"),
            None => "SCHED_OTHER (not real-time)".to_string(),
        };
        s += if self.memory_locked {
            ", memory locked"
        } else {
            ", memory NOT locked"
        };
        match self.pinned_cpu {
            Some(c) => s += &format!(", pinned to CPU {c}"),
            None => s += ", not pinned",
        }
        s += if self.dma_latency_held {
            ", cpu_dma_latency 0"
        } else {
            ", cpu_dma_latency not held"
        };
        if !self.kernel_preemption.is_empty() {
            s += &format!(", kernel {}", self.kernel_preemption);
        }
        s
    }
}

/// Keeps /dev/cpu_dma_latency at 0 µs for as long as it lives: the kernel
/// restores the old value when the file is closed.
pub struct DmaLatencyGuard(#[allow(dead_code)] File);

/// Process-wide: lock all current and future pages (before the loop starts, so
/// no page fault stalls a cycle), hold cpu_dma_latency at 0, and note the
/// kernel's preemption model.
pub fn lock_memory_and_latency(status: &mut RtStatus) -> Option<DmaLatencyGuard> {
    status.kernel_preemption = kernel_preemption();
    use nix::sys::mman::{mlockall, MlockAllFlags};
    match mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        Ok(()) => status.memory_locked = true,
        Err(e) => status.problems.push(format!(
            "mlockall: {e} (needs CAP_IPC_LOCK or a large RLIMIT_MEMLOCK)"
        )),
    }
    match std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
    {
        Ok(mut f) => match f.write_all(&0i32.to_ne_bytes()) {
            Ok(()) => {
                status.dma_latency_held = true;
                return Some(DmaLatencyGuard(f));
            }
            Err(e) => status
                .problems
                .push(format!("/dev/cpu_dma_latency: write: {e}")),
        },
        Err(e) => status.problems.push(format!("/dev/cpu_dma_latency: {e}")),
    }
    None
}

/// On the calling thread: SCHED_FIFO at `priority` and pinning to `cpu`.
pub fn make_current_thread_realtime(priority: u8, cpu: Option<usize>, status: &mut RtStatus) {
    use thread_priority::{
        set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
        ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    };
    match ThreadPriorityValue::try_from(priority) {
        Ok(value) => match set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        ) {
            Ok(()) => status.fifo_priority = Some(priority),
            Err(e) => status.problems.push(format!(
                "SCHED_FIFO {priority}: {e:?} (needs CAP_SYS_NICE or an rtprio limit)"
            )),
        },
        Err(e) => status
            .problems
            .push(format!("SCHED_FIFO priority {priority}: {e}")),
    }
    if let Some(cpu) = cpu {
        let mut set = nix::sched::CpuSet::new();
        match set
            .set(cpu)
            .and_then(|()| nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set))
        {
            Ok(()) => status.pinned_cpu = Some(cpu),
            Err(e) => status.problems.push(format!("pin to CPU {cpu}: {e}")),
        }
    }
}

/// Lets the calling thread run on every CPU but `cpu` (when there is another),
/// so that it never delays the loop pinned there. Best effort: on failure the
/// thread simply stays where it may run.
pub fn keep_off_cpu(cpu: usize) {
    let n = cpu_count();
    if n < 2 {
        return;
    }
    let mut set = nix::sched::CpuSet::new();
    for c in (0..n).filter(|&c| c != cpu) {
        let _ = set.set(c);
    }
    let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
}

/// Touches `bytes` of stack so that the loop never takes a page fault growing
/// it (memory is locked, so the pages stay).
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 64 * 1024;
    fn touch(left: usize) {
        let mut buf = [0u8; CHUNK];
        std::hint::black_box(&mut buf);
        if left > CHUNK {
            touch(left - CHUNK);
        }
    }
    touch(bytes);
}

/// The running kernel's preemption model, as far as this user can tell. A
/// PREEMPT_RT kernel bounds how long any kernel section keeps the loop
/// waiting; without forced preemption (PREEMPT_DYNAMIC's default "none" or
/// "voluntary"), another process's long system call on the loop's CPU can
/// delay a wake-up by milliseconds: keep other work off that CPU.
pub fn kernel_preemption() -> String {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    describe_preemption(
        read("/proc/sys/kernel/version").as_deref().unwrap_or(""),
        read("/sys/kernel/realtime").as_deref(),
        read("/sys/kernel/debug/sched/preempt").as_deref(),
    )
}

/// `version`: /proc/sys/kernel/version (`#1 SMP PREEMPT_DYNAMIC …`);
/// `realtime`: /sys/kernel/realtime (PREEMPT_RT kernels have it, "1");
/// `dynamic_modes`: debugfs sched/preempt, the current mode in parentheses
/// (`none voluntary (full) lazy`), readable by root with debugfs mounted.
pub fn describe_preemption(
    version: &str,
    realtime: Option<&str>,
    dynamic_modes: Option<&str>,
) -> String {
    if realtime.is_some_and(|r| r.trim() == "1") || version.contains("PREEMPT_RT") {
        return "PREEMPT_RT".into();
    }
    if version.contains("PREEMPT_DYNAMIC") {
        let current = dynamic_modes.and_then(|m| {
            m.split_whitespace()
                .find(|w| w.starts_with('('))
                .map(|w| w.trim_matches(['(', ')']).to_string())
        });
        return match current {
            Some(mode) => format!("PREEMPT_DYNAMIC preempt={mode}"),
            None => "PREEMPT_DYNAMIC (mode unknown: sched/preempt in debugfs not readable)".into(),
        };
    }
    if version.contains("PREEMPT") {
        "PREEMPT (full)".into()
    } else {
        "without forced preemption (PREEMPT_NONE or VOLUNTARY)".into()
    }
}

/// Time the hypervisor has taken from `cpu` since boot (the "steal" column of
/// /proc/stat: the vCPU was ready but the host ran something else), ns. Read
/// before and after a run, it tells how many missed periods were the
/// machine's rather than the loop's. 10 ms resolution; `None` where the kernel
/// does not say. Allocates: call it outside the loop.
pub fn stolen_ns(cpu: usize) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks = steal_ticks(&text, cpu)?;
    let per_s = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
        .ok()
        .flatten()
        .filter(|&hz| hz > 0)? as u64;
    Some(ticks * (1_000_000_000 / per_s))
}

/// The steal ticks of `cpu` in the text of /proc/stat.
pub fn steal_ticks(proc_stat: &str, cpu: usize) -> Option<u64> {
    let label = format!("cpu{cpu}");
    let fields = proc_stat
        .lines()
        .map(|l| l.split_whitespace())
        .find_map(|mut f| (f.next() == Some(label.as_str())).then_some(f))?;
    // user nice system idle iowait irq softirq steal ...
    fields.into_iter().nth(7)?.parse().ok()
}

/// Number of CPUs online, for checking `--cpu`.
pub fn cpu_count() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_preemption_model_is_read_from_the_kernel_version_and_debugfs() {
        let rt = "#1 SMP PREEMPT_RT Thu Jan 1 00:00:00 UTC 2026";
        assert_eq!(describe_preemption(rt, None, None), "PREEMPT_RT");
        assert_eq!(
            describe_preemption("#1 SMP PREEMPT_DYNAMIC", Some("1\n"), None),
            "PREEMPT_RT"
        );
        let dynamic = "#1 SMP PREEMPT_DYNAMIC @0";
        assert_eq!(
            describe_preemption(dynamic, None, Some("none voluntary (full) lazy\n")),
            "PREEMPT_DYNAMIC preempt=full"
        );
        assert!(describe_preemption(dynamic, None, None).contains("mode unknown"));
        assert_eq!(
            describe_preemption("#1 SMP PREEMPT", None, None),
            "PREEMPT (full)"
        );
        assert!(describe_preemption("#1 SMP", None, None).contains("without forced"));
    }

    #[test]
    fn this_machines_preemption_model_agrees_with_its_kernel_version() {
        let version = std::fs::read_to_string("/proc/sys/kernel/version").unwrap();
        let realtime = std::fs::read_to_string("/sys/kernel/realtime").ok();
        let got = kernel_preemption();
        // The version's own word for the model: PREEMPT_RT, PREEMPT_DYNAMIC,
        // PREEMPT, or none (a kernel without forced preemption).
        let word = version
            .split_whitespace()
            .find(|w| w.starts_with("PREEMPT"));
        let first = got.split_whitespace().next().unwrap_or("");
        match (realtime.as_deref().map(str::trim), word) {
            (Some("1"), _) => assert_eq!(got, "PREEMPT_RT", "{version}"),
            (_, Some(word)) => assert_eq!(first, word, "{got:?} for {version:?}"),
            (_, None) => assert!(got.starts_with("without forced"), "{got:?} for {version:?}"),
        }
    }

    #[test]
    fn steal_is_the_eighth_value_of_the_cpus_own_line() {
        let stat = "cpu  1059863 0 128894 937427 3729 0 1101 23101 0 0\n\
                    cpu0 528291 0 63727 471213 1213 0 221 12175 0 0\n\
                    cpu1 531571 0 65167 466213 2516 0 879 10925 0 0\n\
                    cpu10 1 0 1 1 1 0 1 77 0 0\n\
                    intr 123 4 5\n";
        assert_eq!(steal_ticks(stat, 0), Some(12175));
        assert_eq!(steal_ticks(stat, 1), Some(10925));
        assert_eq!(steal_ticks(stat, 10), Some(77));
        assert_eq!(steal_ticks(stat, 2), None);
        assert_eq!(
            steal_ticks("cpu1 1 2 3\n", 1),
            None,
            "an old kernel without the column"
        );
        // Linux has reported steal since 2.6.11, for every CPU; CPU 0 always exists.
        assert!(stolen_ns(0).is_some());
    }

    #[test]
    fn realtime_setup_reports_each_step() {
        // Runs on a plain test thread: whatever the privileges, every step
        // either succeeds or says why not, and nothing panics.
        let handle = std::thread::spawn(|| {
            let mut st = RtStatus::default();
            make_current_thread_realtime(10, Some(0), &mut st);
            prefault_stack(256 * 1024);
            st
        });
        let st = handle.join().unwrap();
        assert!(st.fifo_priority.is_some() || st.problems.iter().any(|p| p.contains("SCHED_FIFO")));
        assert!(st.pinned_cpu.is_some() || st.problems.iter().any(|p| p.contains("CPU")));
        let mut bad = RtStatus::default();
        make_current_thread_realtime(200, None, &mut bad);
        assert!(bad.fifo_priority.is_none() && bad.problems[0].contains("200"));
    }
}
