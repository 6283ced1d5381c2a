//! The CiA 402 power drive state machine (IEC 61800-7-201 / CiA 402 part 2, figure "state machine").
//!
//! Evaluated once per process-data exchange in OP from the controlword. The quick stop follows
//! quick stop option code 6 ("stop, stay in Quick stop active"): torque goes to zero at once
//! (this is a torque-mode drive with no ramp of its own), Enable operation returns to Operation
//! enabled. The fault reaction takes one evaluation: Fault reaction active shows for exactly one
//! exchange, then Fault.

/// Statusword bit: ready to switch on.
pub const SW_READY_TO_SWITCH_ON: u16 = 1 << 0;
/// Statusword bit: switched on.
pub const SW_SWITCHED_ON: u16 = 1 << 1;
/// Statusword bit: operation enabled.
pub const SW_OPERATION_ENABLED: u16 = 1 << 2;
/// Statusword bit: fault.
pub const SW_FAULT: u16 = 1 << 3;
/// Statusword bit: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 1 << 4;
/// Statusword bit: quick stop (active low: 0 = quick stop active).
pub const SW_QUICK_STOP: u16 = 1 << 5;
/// Statusword bit: switch on disabled.
pub const SW_SWITCH_ON_DISABLED: u16 = 1 << 6;
/// Statusword bit: remote (the drive follows the fieldbus controlword).
pub const SW_REMOTE: u16 = 1 << 9;

/// Controlword bit: switch on.
pub const CW_SWITCH_ON: u16 = 1 << 0;
/// Controlword bit: enable voltage.
pub const CW_ENABLE_VOLTAGE: u16 = 1 << 1;
/// Controlword bit: quick stop (active low).
pub const CW_QUICK_STOP: u16 = 1 << 2;
/// Controlword bit: enable operation.
pub const CW_ENABLE_OPERATION: u16 = 1 << 3;
/// Controlword bit: fault reset (acts on the rising edge).
pub const CW_FAULT_RESET: u16 = 1 << 7;

/// The states of the power drive system: the bridge's (one definition of CiA 402's states;
/// the emulator is the device side of the same machine).
pub use halc_ethercat::cia402::PowerState;

/// What the controlword asks for (CiA 402 Table "command coding"), bit 7 handled apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Command {
    Shutdown,
    SwitchOn,
    SwitchOnAndEnable,
    DisableVoltage,
    QuickStop,
}

fn decode(controlword: u16) -> Command {
    if controlword & CW_ENABLE_VOLTAGE == 0 {
        Command::DisableVoltage
    } else if controlword & CW_QUICK_STOP == 0 {
        Command::QuickStop
    } else if controlword & CW_SWITCH_ON == 0 {
        Command::Shutdown
    } else if controlword & CW_ENABLE_OPERATION == 0 {
        Command::SwitchOn
    } else {
        Command::SwitchOnAndEnable
    }
}

/// The state machine with its fault latch.
#[derive(Debug, Clone)]
pub struct PowerStateMachine {
    state: PowerState,
    previous_controlword: u16,
    /// A fault waiting to be taken (from the control channel or the watchdog), with its code.
    pending_fault: Option<u16>,
    error_code: u16,
}

impl Default for PowerStateMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl PowerStateMachine {
    /// A drive that has just powered up.
    pub fn new() -> Self {
        Self {
            state: PowerState::NotReadyToSwitchOn,
            previous_controlword: 0,
            pending_fault: None,
            error_code: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> PowerState {
        self.state
    }

    /// The error code (0x603F): the code of the last fault until it is reset.
    pub fn error_code(&self) -> u16 {
        self.error_code
    }

    /// Whether torque may be applied (only in Operation enabled).
    pub fn torque_enabled(&self) -> bool {
        self.state == PowerState::OperationEnabled
    }

    /// Raises a fault with the given error code (CiA 402 error codes, e.g. 0x2310
    /// over-current). Taken at the next evaluation, or at once with [`Self::fault_now`].
    pub fn raise_fault(&mut self, error_code: u16) {
        self.pending_fault = Some(error_code);
    }

    /// Goes to Fault immediately (no fieldbus evaluation needed: the fault reaction of a drive
    /// whose outputs stopped arriving).
    pub fn fault_now(&mut self, error_code: u16) {
        self.pending_fault = None;
        self.error_code = error_code;
        self.state = PowerState::Fault;
    }

    /// Powers the stage off without a fault (the fieldbus left OP): Switch on disabled, unless
    /// faulted.
    pub fn disable(&mut self) {
        if !matches!(
            self.state,
            PowerState::Fault | PowerState::FaultReactionActive
        ) {
            self.state = PowerState::SwitchOnDisabled;
        }
    }

    /// One evaluation with the controlword of this exchange.
    pub fn step(&mut self, controlword: u16) {
        let reset_edge =
            controlword & CW_FAULT_RESET != 0 && self.previous_controlword & CW_FAULT_RESET == 0;
        self.previous_controlword = controlword;

        if let Some(code) = self.pending_fault.take() {
            if self.state != PowerState::Fault {
                self.error_code = code;
                self.state = PowerState::FaultReactionActive;
                return;
            }
        }

        use PowerState as S;
        let command = decode(controlword);
        self.state = match (self.state, command) {
            (S::NotReadyToSwitchOn, _) => S::SwitchOnDisabled,
            (S::FaultReactionActive, _) => S::Fault,
            (S::Fault, _) if reset_edge => {
                self.error_code = 0;
                S::SwitchOnDisabled
            }
            (S::Fault, _) => S::Fault,
            // While bit 7 is set no other command is taken (fault reset has priority).
            (s, _) if controlword & CW_FAULT_RESET != 0 => s,
            (S::SwitchOnDisabled, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchOnDisabled, _) => S::SwitchOnDisabled,
            (S::ReadyToSwitchOn, Command::SwitchOn | Command::SwitchOnAndEnable) => S::SwitchedOn,
            (S::ReadyToSwitchOn, Command::DisableVoltage | Command::QuickStop) => {
                S::SwitchOnDisabled
            }
            (S::ReadyToSwitchOn, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, Command::SwitchOnAndEnable) => S::OperationEnabled,
            (S::SwitchedOn, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, Command::DisableVoltage | Command::QuickStop) => S::SwitchOnDisabled,
            (S::SwitchedOn, Command::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, Command::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, Command::Shutdown) => S::ReadyToSwitchOn,
            (S::OperationEnabled, Command::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, Command::QuickStop) => S::QuickStopActive,
            (S::OperationEnabled, Command::SwitchOnAndEnable) => S::OperationEnabled,
            (S::QuickStopActive, Command::SwitchOnAndEnable) => S::OperationEnabled,
            (S::QuickStopActive, Command::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, _) => S::QuickStopActive,
        };
    }

    /// The statusword (0x6041) for the current state.
    pub fn statusword(&self) -> u16 {
        use PowerState as S;
        let state_bits = match self.state {
            S::NotReadyToSwitchOn => 0,
            S::SwitchOnDisabled => SW_SWITCH_ON_DISABLED,
            S::ReadyToSwitchOn => SW_QUICK_STOP | SW_READY_TO_SWITCH_ON,
            S::SwitchedOn => SW_QUICK_STOP | SW_READY_TO_SWITCH_ON | SW_SWITCHED_ON,
            S::OperationEnabled => {
                SW_QUICK_STOP | SW_READY_TO_SWITCH_ON | SW_SWITCHED_ON | SW_OPERATION_ENABLED
            }
            S::QuickStopActive => SW_READY_TO_SWITCH_ON | SW_SWITCHED_ON | SW_OPERATION_ENABLED,
            S::FaultReactionActive => {
                SW_READY_TO_SWITCH_ON | SW_SWITCHED_ON | SW_OPERATION_ENABLED | SW_FAULT
            }
            S::Fault => SW_FAULT,
        };
        let voltage = if self.state == S::NotReadyToSwitchOn {
            0
        } else {
            SW_VOLTAGE_ENABLED
        };
        state_bits | voltage | SW_REMOTE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enabled() -> PowerStateMachine {
        let mut sm = PowerStateMachine::new();
        for cw in [0x0000, 0x0006, 0x0007, 0x000f] {
            sm.step(cw);
        }
        assert_eq!(sm.state(), PowerState::OperationEnabled);
        sm
    }

    #[test]
    fn shutdown_switch_on_enable_reaches_operation_enabled_with_standard_statuswords() {
        let mut sm = PowerStateMachine::new();
        assert_eq!(sm.statusword() & 0x4f, 0x00);
        sm.step(0);
        assert_eq!(sm.statusword() & 0x4f, 0x40);
        sm.step(0x06);
        assert_eq!(sm.statusword() & 0x6f, 0x21);
        sm.step(0x07);
        assert_eq!(sm.statusword() & 0x6f, 0x23);
        assert!(!sm.torque_enabled());
        sm.step(0x0f);
        assert_eq!(sm.statusword() & 0x6f, 0x27);
        assert!(sm.torque_enabled());
    }

    #[test]
    fn quick_stop_removes_torque_and_enable_operation_resumes() {
        let mut sm = enabled();
        sm.step(0x0b);
        assert_eq!(sm.state(), PowerState::QuickStopActive);
        assert_eq!(sm.statusword() & 0x6f, 0x07);
        assert!(!sm.torque_enabled());
        sm.step(0x0f);
        assert!(sm.torque_enabled());
        sm.step(0x00);
        assert_eq!(sm.state(), PowerState::SwitchOnDisabled);
    }

    #[test]
    fn a_fault_passes_through_the_fault_reaction_and_a_rising_reset_edge_clears_it() {
        let mut sm = enabled();
        sm.raise_fault(0x2310);
        sm.step(0x0f);
        assert_eq!(sm.state(), PowerState::FaultReactionActive);
        assert_eq!(sm.statusword() & 0x4f, 0x0f);
        assert!(!sm.torque_enabled());
        sm.step(0x0f);
        assert_eq!(sm.state(), PowerState::Fault);
        assert_eq!(sm.statusword() & 0x4f, 0x08);
        assert_eq!(sm.error_code(), 0x2310);
        // Enable operation does nothing in Fault.
        sm.step(0x0f);
        assert_eq!(sm.state(), PowerState::Fault);
        sm.step(0x8f);
        assert_eq!(sm.state(), PowerState::SwitchOnDisabled);
        assert_eq!(sm.error_code(), 0);
    }

    #[test]
    fn a_held_fault_reset_bit_is_not_an_edge() {
        let mut sm = enabled();
        sm.step(0x80);
        sm.fault_now(0x8130);
        sm.step(0x80);
        assert_eq!(sm.state(), PowerState::Fault);
        sm.step(0x00);
        sm.step(0x80);
        assert_eq!(sm.state(), PowerState::SwitchOnDisabled);
    }

    #[test]
    fn disable_voltage_from_every_powered_state_goes_to_switch_on_disabled() {
        for prefix in [&[0x06][..], &[0x06, 0x07], &[0x06, 0x07, 0x0f]] {
            let mut sm = PowerStateMachine::new();
            sm.step(0);
            for &cw in prefix {
                sm.step(cw);
            }
            sm.step(0x00);
            assert_eq!(sm.state(), PowerState::SwitchOnDisabled, "after {prefix:?}");
        }
    }
}
