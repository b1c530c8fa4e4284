//! The peripheral layer of the I/O board firmware: STM32F4 registers behind
//! the traits rdb-firmware's logic uses (embedded-hal PWM and GPIO,
//! [`AdcInputs`]), the UART's interrupt and its byte rings, the 1 kHz
//! SysTick, and the main loop. Two images use it: `blackpill` (the real
//! board, STM32F411CE) and `emulator` (qemu's netduinoplus2, STM32F405:
//! no clock controller, the plant instead of the ADC).
#![no_std]

pub mod usb;

use core::cell::RefCell;
use core::convert::Infallible;
use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use cortex_m::interrupt::Mutex;
use cortex_m::peripheral::syst::SystClkSource;
use embedded_hal::digital::{ErrorType as PinErrorType, InputPin, OutputPin};
use embedded_hal::pwm::{ErrorType as PwmErrorType, SetDutyCycle};
use firmware::io::{AdcInputs, AdcOverrun, HBridge, Io};
use firmware::rdb_protocol::AdcReadings;
use firmware::ring::ByteRing;
use firmware::{BoardConfig, Firmware};
use stm32f4::stm32f411::{self as pac, interrupt, Interrupt, NVIC};

/// Host bytes, from the UART interrupt to the main loop: 20 per COMMAND,
/// room for 12 ms of them should the main loop be held up.
pub(crate) static RX: ByteRing<256> = ByteRing::new();
/// Board frames, from the endpoint to the UART interrupt: a HELLO and a
/// SAMPLE per tick (48 bytes), room for 10 ticks.
pub(crate) static TX: ByteRing<512> = ByteRing::new();
/// The UART, shared by its interrupt (receive, transmit) and the main loop
/// (which enables the transmit interrupt).
static UART: Mutex<RefCell<Option<pac::USART1>>> = Mutex::new(RefCell::new(None));
/// SysTick periods since reset.
static TICKS: AtomicU32 = AtomicU32::new(0);
/// Whether USART1's TXE interrupt is enabled (saves a register
/// read-modify-write per interrupt, each a slow exit in qemu).
static TXE_INTERRUPT: AtomicBool = AtomicBool::new(false);
/// Receive overruns (a byte lost in the UART before the interrupt read it).
static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);

/// PWM: TIM3 at 20 kHz (out of hearing), channels 1-3 (PA6, PA7, PB0).
const PWM_HZ: u32 = 20_000;

/// What differs between the real board and the emulated one.
pub struct Platform {
    /// Core clock, Hz (SysTick counts it).
    pub core_hz: u32,
    /// TIM3's input clock, Hz.
    pub tim3_hz: u32,
    /// USART1 BRR (mantissa, fraction) for 921600 baud.
    pub usart_brr: (u16, u8),
    /// The host link: USART1 ([`Interrupt::USART1`]) or USB
    /// ([`Interrupt::OTG_FS`], started by [`usb::init`] before [`run`]).
    pub host_link: Interrupt,
    /// Whether the supply-fault (PB6) and magnet-fault (PB7) lines are
    /// wired and read. The emulator's machine models no GPIO input (its
    /// reads are 0, which would be a fault): there they are not.
    pub fault_lines: bool,
}

impl Platform {
    /// The Black Pill at 84 MHz ([`clocks_84mhz`]), the host on `host_link`.
    pub const fn blackpill(host_link: Interrupt) -> Platform {
        Platform {
            core_hz: 84_000_000,
            // APB1 runs at 42 MHz; its timers at twice that.
            tim3_hz: 84_000_000,
            // 84 MHz / (16 x 921600) = 5.696: mantissa 5, fraction 11/16.
            usart_brr: (5, 11),
            host_link,
            fault_lines: true,
        }
    }
}

/// The ADC channels, in SAMPLE order: pots 0-2 on PA1-PA3 (IN1-IN3), the
/// motor shunt on PA4 (IN4), the magnet shunt on PA5 (IN5). PA0 is left to
/// the Black Pill's KEY button.
pub const ADC_CHANNELS: [u8; 5] = [1, 2, 3, 4, 5];

/// The supply-fault and magnet-fault lines: PB6 and PB7 (active low).
pub const FAULT_LINES: [u8; 2] = [6, 7];

/// One TIM3 compare channel as embedded-hal PWM.
pub struct PwmChannel<'a> {
    tim: &'a pac::TIM3,
    channel: usize,
    max: u16,
}

impl PwmErrorType for PwmChannel<'_> {
    type Error = Infallible;
}

impl SetDutyCycle for PwmChannel<'_> {
    fn max_duty_cycle(&self) -> u16 {
        self.max
    }

    fn set_duty_cycle(&mut self, duty: u16) -> Result<(), Infallible> {
        let duty = duty.min(self.max);
        self.tim.ccr(self.channel).write(|w| w.ccr().set(duty));
        Ok(())
    }
}

/// A push-pull output on GPIOB.
pub struct PortBPin<'a> {
    port: &'a pac::GPIOB,
    pin: u8,
}

impl PinErrorType for PortBPin<'_> {
    type Error = Infallible;
}

impl OutputPin for PortBPin<'_> {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.port.bsrr().write(|w| w.br(self.pin).set_bit());
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Infallible> {
        self.port.bsrr().write(|w| w.bs(self.pin).set_bit());
        Ok(())
    }
}

/// A fault line on port B: an input with the chip's pull-up, low while
/// the fault's open-drain output pulls it down; never low if not `wired`.
pub struct PortBFaultLine<'a> {
    port: &'a pac::GPIOB,
    pin: u8,
    wired: bool,
}

impl PinErrorType for PortBFaultLine<'_> {
    type Error = Infallible;
}

impl InputPin for PortBFaultLine<'_> {
    fn is_high(&mut self) -> Result<bool, Infallible> {
        self.is_low().map(|low| !low)
    }

    fn is_low(&mut self) -> Result<bool, Infallible> {
        Ok(self.wired && self.port.idr().read().idr(self.pin).is_low())
    }
}

/// ADC1 converting the five channels one after the other, by software
/// start, at 84 cycles each (4 µs in all at 21 MHz).
pub struct Adc1 {
    adc: pac::ADC1,
}

impl AdcInputs for Adc1 {
    fn read(&mut self) -> Result<AdcReadings, AdcOverrun> {
        let mut counts = [0u16; 5];
        for (count, &channel) in counts.iter_mut().zip(&ADC_CHANNELS) {
            // SAFETY: SQ1 takes a channel number 0..=18; ADC_CHANNELS are 1..=5.
            self.adc.sqr3().write(|w| unsafe { w.sq(0).bits(channel) });
            self.adc.cr2().modify(|_, w| w.swstart().start());
            // A conversion takes 96 ADC cycles (384 core cycles); far more
            // polls than that mean the converter is stuck.
            let mut polls = 0u32;
            while self.adc.sr().read().eoc().is_not_complete() {
                polls += 1;
                if polls > 10_000 {
                    return Err(AdcOverrun);
                }
            }
            *count = self.adc.dr().read().data().bits() & 0x0FFF;
        }
        Ok(AdcReadings {
            pots: [counts[0], counts[1], counts[2]],
            motor_shunt: counts[3],
            magnet_shunt: counts[4],
        })
    }
}

impl Adc1 {
    /// Powers ADC1 up: 12 bits, right-aligned, PCLK2/4, 84-cycle sampling.
    pub fn new(adc: pac::ADC1, common: pac::ADC_COMMON) -> Self {
        common.ccr().modify(|_, w| w.adcpre().div4());
        for &channel in &ADC_CHANNELS {
            adc.smpr2().modify(|_, w| w.smp(channel).cycles84());
        }
        adc.cr1().modify(|_, w| w.res().twelve_bit());
        adc.cr2().modify(|_, w| w.align().right().adon().enabled());
        Adc1 { adc }
    }
}

/// Sets up the pins, TIM3's PWM, USART1 and SysTick, then runs the
/// firmware on `adc` forever. `board_id` goes into HELLO.
pub fn run<A: AdcInputs>(
    dp: pac::Peripherals,
    mut cp: cortex_m::Peripherals,
    platform: &Platform,
    adc_for: impl FnOnce(pac::ADC1, pac::ADC_COMMON) -> A,
    board_id: u32,
) -> ! {
    let rcc = &dp.RCC;
    rcc.ahb1enr()
        .modify(|_, w| w.gpioaen().enabled().gpioben().enabled());
    rcc.apb1enr().modify(|_, w| w.tim3en().enabled());
    rcc.apb2enr()
        .modify(|_, w| w.usart1en().enabled().adc1en().enabled());

    // PA9/PA10: USART1 TX/RX (AF7). PA6/PA7: TIM3 CH1/CH2 (AF2). PA1-PA5: analogue.
    let gpioa = &dp.GPIOA;
    gpioa.afrh().modify(|_, w| w.afrh9().af7().afrh10().af7());
    gpioa.afrl().modify(|_, w| w.afrl6().af2().afrl7().af2());
    gpioa.moder().modify(|_, w| {
        for &ch in &ADC_CHANNELS {
            w.moder(ch).analog();
        }
        w.moder6()
            .alternate()
            .moder7()
            .alternate()
            .moder9()
            .alternate()
            .moder10()
            .alternate()
    });
    // PB0: TIM3 CH3 (AF2). PB12-14: bridge directions, PB8/PB9: magnets.
    // PB6/PB7: the supply-fault and magnet-fault lines (inputs, pulled up).
    let gpiob = &dp.GPIOB;
    gpiob.afrl().modify(|_, w| w.afrl0().af2());
    gpiob.moder().modify(|_, w| {
        w.moder0().alternate();
        for pin in [8, 9, 12, 13, 14] {
            w.moder(pin).output();
        }
        w.moder(FAULT_LINES[0])
            .input()
            .moder(FAULT_LINES[1])
            .input()
    });
    gpiob.pupdr().modify(|_, w| {
        w.pupdr(FAULT_LINES[0])
            .pull_up()
            .pupdr(FAULT_LINES[1])
            .pull_up()
    });

    // TIM3: up-counting PWM mode 1 on CH1-3. The compare registers are NOT
    // preloaded: `Io::set_pwm` writes 0 before it flips a bridge's
    // direction, and that 0 must take effect at once, not at the next
    // update event (with preload the old magnitude drove the new way round
    // for up to a PWM period). A write mid-period changes that period only.
    let tim3 = &dp.TIM3;
    let max = (platform.tim3_hz / PWM_HZ - 1).min(u32::from(u16::MAX)) as u16;
    tim3.psc().write(|w| w.psc().set(0));
    tim3.arr().write(|w| w.arr().set(max));
    tim3.ccmr1_output().modify(|_, w| {
        w.oc1m()
            .pwm_mode1()
            .oc1pe()
            .disabled()
            .oc2m()
            .pwm_mode1()
            .oc2pe()
            .disabled()
    });
    tim3.ccmr2_output()
        .modify(|_, w| w.oc3m().pwm_mode1().oc3pe().disabled());
    for ch in 0..3 {
        tim3.ccr(ch).write(|w| w.ccr().set(0));
    }
    tim3.ccer()
        .modify(|_, w| w.cc1e().set_bit().cc2e().set_bit().cc3e().set_bit());
    tim3.egr().write(|w| w.ug().update());
    tim3.cr1().modify(|_, w| w.arpe().enabled().cen().enabled());

    let adc = adc_for(dp.ADC1, dp.ADC_COMMON);
    // USART1: 8N1, receive interrupt; transmit interrupt while TX holds bytes.
    let usart = dp.USART1;
    let (mantissa, fraction) = platform.usart_brr;
    usart
        .brr()
        .write(|w| w.div_mantissa().set(mantissa).div_fraction().set(fraction));
    usart.cr1().write(|w| {
        w.ue()
            .enabled()
            .te()
            .enabled()
            .re()
            .enabled()
            .rxneie()
            .enabled()
    });
    cortex_m::interrupt::free(|cs| UART.borrow(cs).replace(Some(usart)));

    let pwm = |channel| PwmChannel {
        tim: tim3,
        channel,
        max,
    };
    let pin = |pin| PortBPin { port: gpiob, pin };
    let bridges = [
        HBridge {
            pwm: pwm(0),
            direction: pin(12),
        },
        HBridge {
            pwm: pwm(1),
            direction: pin(13),
        },
        HBridge {
            pwm: pwm(2),
            direction: pin(14),
        },
    ];
    let config = BoardConfig {
        board_id,
        ..BoardConfig::DEFAULT
    };
    let fault_line = |pin| PortBFaultLine {
        port: gpiob,
        pin,
        wired: platform.fault_lines,
    };
    let io = Io::new(
        bridges,
        [pin(8), pin(9)],
        FAULT_LINES.map(fault_line),
        adc,
        &TX,
        config.pwm_full_scale,
    );
    let mut fw = Firmware::new(io, config, &RX);

    if platform.host_link == Interrupt::USART1 {
        // SAFETY: enabling the interrupt is sound once UART holds the USART
        // its handler uses (set above); it shares nothing else unguarded.
        unsafe { NVIC::unmask(Interrupt::USART1) };
    }
    let syst = &mut cp.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(platform.core_hz / 1000 - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();

    loop {
        fw.poll(TICKS.load(Ordering::Acquire));
        if !TX.is_empty() {
            // The link's handler sends what it can, then waits for its
            // next interrupt (TXE, or the USB's).
            NVIC::pend(platform.host_link);
        }
        // Sleep until an interrupt, unless one came since the poll.
        if RX.is_empty() && TICKS.load(Ordering::Acquire) == fw.ticks_served() {
            cortex_m::asm::wfi();
        }
    }
}

/// The Black Pill's clocks: HSE 25 MHz -> PLL (M 25, N 336, P 4, Q 7): 84 MHz core and APB2, 42 MHz
/// APB1, 48 MHz for USB; flash 2 wait states.
pub fn clocks_84mhz(rcc: &pac::RCC, flash: &pac::FLASH) {
    rcc.cr().modify(|_, w| w.hseon().on());
    while rcc.cr().read().hserdy().is_not_ready() {}
    // SAFETY: M 25, N 336, Q 7 are within the reference manual's ranges
    // (2..=63, 50..=432, 2..=15) and give a 1 MHz PLL input, 336 MHz VCO.
    rcc.pllcfgr().write(|w| unsafe {
        w.pllsrc()
            .hse()
            .pllm()
            .bits(25)
            .plln()
            .bits(336)
            .pllp()
            .div4()
            .pllq()
            .bits(7)
    });
    rcc.cr().modify(|_, w| w.pllon().on());
    while rcc.cr().read().pllrdy().is_not_ready() {}
    flash.acr().modify(|_, w| {
        w.latency()
            .ws2()
            .prften()
            .enabled()
            .icen()
            .enabled()
            .dcen()
            .enabled()
    });
    rcc.cfgr()
        .modify(|_, w| w.hpre().div1().ppre1().div2().ppre2().div1());
    rcc.cfgr().modify(|_, w| w.sw().pll());
    while !rcc.cfgr().read().sws().is_pll() {}
}

/// The board id in HELLO: the 96-bit unique device id folded to 32 bits.
pub fn unique_id_hash() -> u32 {
    // The factory-programmed id at 0x1FFF7A10 (RM0383 §24.2).
    let id = 0x1FFF_7A10 as *const u32;
    // SAFETY: the unique-id words are readable, aligned, always present on
    // the STM32F411 and never written.
    let words = unsafe {
        [
            id.read_volatile(),
            id.add(1).read_volatile(),
            id.add(2).read_volatile(),
        ]
    };
    words[0] ^ words[1].rotate_left(11) ^ words[2].rotate_left(22)
}

#[cortex_m_rt::exception]
fn SysTick() {
    TICKS.fetch_add(1, Ordering::Release);
}

#[interrupt]
fn USART1() {
    cortex_m::interrupt::free(|cs| {
        let uart = UART.borrow(cs).borrow();
        let Some(uart) = uart.as_ref() else { return };
        loop {
            let sr = uart.sr().read();
            if sr.ore().bit_is_set() {
                RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
            }
            if sr.rxne().bit_is_set() {
                // Reading DR clears RXNE (and ORE after the SR read).
                RX.push(uart.dr().read().dr().bits() as u8);
                continue;
            }
            if sr.txe().bit_is_set() {
                if let Some(byte) = TX.pop() {
                    uart.dr().write(|w| w.dr().set(u16::from(byte)));
                    continue;
                }
            }
            break;
        }
        // TXE interrupts only while there is something to send.
        let more = !TX.is_empty();
        if TXE_INTERRUPT.swap(more, Ordering::Relaxed) != more {
            uart.cr1().modify(|_, w| w.txeie().bit(more));
        }
    });
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // The endpoint never panics on input; should anything else, force the
    // motors' PWM outputs inactive so the bridges see 0 %: TIM3 is a
    // hardware timer and would go on at the last duty, and the protocol
    // watchdog ran in the main loop that stops here.
    cortex_m::interrupt::disable();
    // SAFETY: nothing runs after the panic handler (interrupts are off and
    // it never returns), so this is the only user of TIM3 from here on.
    let tim3 = unsafe { pac::TIM3::steal() };
    // OCxM is not preloaded: the outputs go low at once, whatever the
    // compare registers hold.
    tim3.ccmr1_output()
        .modify(|_, w| w.oc1m().force_inactive().oc2m().force_inactive());
    tim3.ccmr2_output().modify(|_, w| w.oc3m().force_inactive());
    loop {
        cortex_m::asm::wfi();
    }
}
