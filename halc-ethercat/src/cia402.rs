//! The CiA 402 power state machine as a MainDevice drives it: the state a statusword (0x6041)
//! reports and the controlword (0x6040) that moves a drive towards what the contract asks.

/// The power state of a drive, from its statusword.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PowerState {
    /// Not ready to switch on (drive initialising).
    NotReadyToSwitchOn,
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on (power stage on, no torque).
    SwitchedOn,
    /// Operation enabled: the drive follows the target torque.
    OperationEnabled,
    /// Quick stop active.
    QuickStopActive,
    /// Fault reaction active.
    FaultReactionActive,
    /// Fault.
    Fault,
}

impl PowerState {
    /// The state a statusword reports (bits 0-3, 5, 6 per CiA 402).
    pub fn of(statusword: u16) -> Self {
        match (statusword & 0x4f, statusword & 0x6f) {
            (0x00, _) => Self::NotReadyToSwitchOn,
            (0x40, _) => Self::SwitchOnDisabled,
            (_, 0x21) => Self::ReadyToSwitchOn,
            (_, 0x23) => Self::SwitchedOn,
            (_, 0x27) => Self::OperationEnabled,
            (_, 0x07) => Self::QuickStopActive,
            (0x0f, _) => Self::FaultReactionActive,
            (0x08, _) => Self::Fault,
            // Combinations the standard does not define: treat as not ready.
            _ => Self::NotReadyToSwitchOn,
        }
    }

    /// The name used in messages.
    pub fn name(self) -> &'static str {
        match self {
            Self::NotReadyToSwitchOn => "Not ready to switch on",
            Self::SwitchOnDisabled => "Switch on disabled",
            Self::ReadyToSwitchOn => "Ready to switch on",
            Self::SwitchedOn => "Switched on",
            Self::OperationEnabled => "Operation enabled",
            Self::QuickStopActive => "Quick stop active",
            Self::FaultReactionActive => "Fault reaction active",
            Self::Fault => "Fault",
        }
    }

    /// In Fault or on the way there.
    pub fn is_fault(self) -> bool {
        matches!(self, Self::Fault | Self::FaultReactionActive)
    }
}

/// Controlword commands (CiA 402 device control).
pub mod controlword {
    /// Shutdown: to Ready to switch on.
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on: to Switched on.
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation: to Operation enabled (also from Quick stop active).
    pub const ENABLE_OPERATION: u16 = 0x000f;
    /// Disable voltage: to Switch on disabled.
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop: from Operation enabled to Quick stop active (torque off, CST).
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset: its rising edge leaves Fault.
    pub const FAULT_RESET: u16 = 0x0080;
}

/// What the bridge wants of a drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Torque off, power stage off where the drive allows (quick stop from Operation
    /// enabled, so the drive takes its own stop reaction).
    Disabled,
    /// Operation enabled.
    Enabled,
    /// Clear a fault: controlword 0 then the fault reset bit (one edge per two exchanges).
    FaultReset,
}

/// The controlword for this exchange, given the drive's last statusword, the target and the
/// controlword sent last (for the fault reset edge).
pub fn next_controlword(statusword: u16, target: Target, last_sent: u16) -> u16 {
    use controlword as cw;
    let state = PowerState::of(statusword);
    match target {
        Target::Enabled => match state {
            PowerState::SwitchOnDisabled => cw::SHUTDOWN,
            PowerState::ReadyToSwitchOn => cw::SWITCH_ON,
            PowerState::SwitchedOn | PowerState::OperationEnabled | PowerState::QuickStopActive => {
                cw::ENABLE_OPERATION
            }
            // Not ready, fault reaction, fault: wait (a fault needs Target::FaultReset).
            _ => cw::DISABLE_VOLTAGE,
        },
        Target::Disabled => match state {
            PowerState::OperationEnabled | PowerState::QuickStopActive => cw::QUICK_STOP,
            _ => cw::SHUTDOWN,
        },
        Target::FaultReset => {
            if state.is_fault() && last_sent & cw::FAULT_RESET == 0 {
                cw::FAULT_RESET
            } else {
                cw::DISABLE_VOLTAGE
            }
        }
    }
}

/// A short name of a CiA 402 / DS 301 error code (0x603F), for messages; `None` if unknown.
pub fn error_code_name(code: u16) -> Option<&'static str> {
    Some(match code {
        0x2310 => "continuous over-current",
        0x2320 => "short circuit",
        0x3210 => "DC link over-voltage",
        0x3220 => "DC link under-voltage",
        0x4210 => "over-temperature",
        0x5530 => "EEPROM error",
        0x7121 => "motor blocked",
        0x7305 => "incremental encoder fault",
        0x8130 => "life guard / process data watchdog",
        0x8611 => "following error",
        0xff00..=0xffff => "manufacturer specific",
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A drive's statusword after a controlword, per the CiA 402 transitions (for the test).
    fn drive_answers(state: PowerState, cw: u16, last: u16) -> PowerState {
        use PowerState as S;
        if state == S::Fault {
            return if cw & 0x80 != 0 && last & 0x80 == 0 {
                S::SwitchOnDisabled
            } else {
                S::Fault
            };
        }
        match (state, cw & 0x8f) {
            (_, c) if c & 0x02 == 0 => S::SwitchOnDisabled,
            (S::OperationEnabled, c) if c & 0x07 == 0x02 => S::QuickStopActive,
            (_, 0x06) => S::ReadyToSwitchOn,
            (S::ReadyToSwitchOn, 0x07) => S::SwitchedOn,
            (S::SwitchedOn | S::QuickStopActive | S::OperationEnabled, 0x0f) => S::OperationEnabled,
            (s, _) => s,
        }
    }

    fn word(state: PowerState) -> u16 {
        use PowerState as S;
        match state {
            S::NotReadyToSwitchOn => 0x00,
            S::SwitchOnDisabled => 0x40,
            S::ReadyToSwitchOn => 0x21,
            S::SwitchedOn => 0x23,
            S::OperationEnabled => 0x27,
            S::QuickStopActive => 0x07,
            S::FaultReactionActive => 0x0f,
            S::Fault => 0x08,
        }
    }

    #[test]
    fn every_statusword_of_the_standard_decodes_with_other_bits_set() {
        for s in [
            PowerState::NotReadyToSwitchOn,
            PowerState::SwitchOnDisabled,
            PowerState::ReadyToSwitchOn,
            PowerState::SwitchedOn,
            PowerState::OperationEnabled,
            PowerState::QuickStopActive,
            PowerState::FaultReactionActive,
            PowerState::Fault,
        ] {
            // Voltage enabled, remote, target reached, CST following: bits 4, 9, 10, 12.
            assert_eq!(PowerState::of(word(s) | 0x1610), s, "{}", s.name());
        }
    }

    #[test]
    fn the_controlwords_lead_every_state_to_the_target() {
        use PowerState as S;
        for start in [
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::QuickStopActive,
            S::Fault,
        ] {
            let mut state = start;
            let mut last = 0;
            for target in [
                Target::FaultReset,
                Target::Enabled,
                Target::Disabled,
                Target::Enabled,
            ] {
                for _ in 0..6 {
                    let cw = next_controlword(word(state), target, last);
                    state = drive_answers(state, cw, last);
                    last = cw;
                }
                let want = match target {
                    Target::FaultReset => !state.is_fault(),
                    Target::Enabled => state == S::OperationEnabled,
                    Target::Disabled => matches!(state, S::QuickStopActive | S::ReadyToSwitchOn),
                };
                assert!(
                    want,
                    "from {} towards {target:?}: {}",
                    start.name(),
                    state.name()
                );
            }
        }
    }

    #[test]
    fn a_fault_is_not_enabled_without_a_reset_and_the_reset_is_an_edge() {
        assert_eq!(
            next_controlword(0x08, Target::Enabled, 0),
            controlword::DISABLE_VOLTAGE
        );
        assert_eq!(
            next_controlword(0x08, Target::FaultReset, 0),
            controlword::FAULT_RESET
        );
        assert_eq!(
            next_controlword(0x08, Target::FaultReset, 0x80),
            0,
            "the bit falls before it rises again"
        );
        assert_eq!(error_code_name(0x2310), Some("continuous over-current"));
        assert_eq!(error_code_name(0x1234), None);
    }
}
