#!/usr/bin/env python3
"""Generate the firmware's pin tables from hardware/pinmap.toml.

Writes board/hal/hal_pins.h (logical GPIO names) and
board/port/stm32f405/pins_gen.h / pins_gen.c (the pad table the STM32 port
configures at boot). `--check` writes nothing and exits 1 if any output is
stale. Standard library only, so it runs before the virtual environment
exists.

Every alternate function is checked against a transcription of DS8626 Rev 9
Table 9 (alternate function mapping) for the pads of the LQFP64 package, and
every analog input against Table 7 (pin definitions).
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PINMAP = ROOT / "hardware" / "pinmap.toml"
OUT_HAL = ROOT / "board" / "hal" / "hal_pins.h"
OUT_PORT_H = ROOT / "board" / "port" / "stm32f405" / "pins_gen.h"
OUT_PORT_C = ROOT / "board" / "port" / "stm32f405" / "pins_gen.c"

# DS8626 Rev 9 Table 9, LQFP64 pads, AF1-AF9 (the peripherals this board can
# route: timers, SPI, U(S)ARTs, CAN). "pad": "AF:function ...".
_AF_TABLE = {
    "PA0": "1:TIM2_CH1 2:TIM5_CH1 3:TIM8_ETR 7:USART2_CTS 8:UART4_TX",
    "PA1": "1:TIM2_CH2 2:TIM5_CH2 7:USART2_RTS 8:UART4_RX",
    "PA2": "1:TIM2_CH3 2:TIM5_CH3 3:TIM9_CH1 7:USART2_TX",
    "PA3": "1:TIM2_CH4 2:TIM5_CH4 3:TIM9_CH2 7:USART2_RX",
    "PA4": "5:SPI1_NSS 6:SPI3_NSS 7:USART2_CK",
    "PA5": "1:TIM2_CH1 3:TIM8_CH1N 5:SPI1_SCK",
    "PA6": "1:TIM1_BKIN 2:TIM3_CH1 3:TIM8_BKIN 5:SPI1_MISO 9:TIM13_CH1",
    "PA7": "1:TIM1_CH1N 2:TIM3_CH2 3:TIM8_CH1N 5:SPI1_MOSI 9:TIM14_CH1",
    "PA8": "1:TIM1_CH1 4:I2C3_SCL 7:USART1_CK",
    "PA9": "1:TIM1_CH2 4:I2C3_SMBA 7:USART1_TX",
    "PA10": "1:TIM1_CH3 7:USART1_RX",
    "PA11": "1:TIM1_CH4 7:USART1_CTS 9:CAN1_RX",
    "PA12": "1:TIM1_ETR 7:USART1_RTS 9:CAN1_TX",
    "PA13": "",
    "PA14": "",
    "PA15": "1:TIM2_CH1 5:SPI1_NSS 6:SPI3_NSS",
    "PB0": "1:TIM1_CH2N 2:TIM3_CH3 3:TIM8_CH2N",
    "PB1": "1:TIM1_CH3N 2:TIM3_CH4 3:TIM8_CH3N",
    "PB2": "",
    "PB3": "1:TIM2_CH2 5:SPI1_SCK 6:SPI3_SCK",
    "PB4": "2:TIM3_CH1 5:SPI1_MISO 6:SPI3_MISO",
    "PB5": "2:TIM3_CH2 4:I2C1_SMBA 5:SPI1_MOSI 6:SPI3_MOSI 9:CAN2_RX",
    "PB6": "2:TIM4_CH1 4:I2C1_SCL 7:USART1_TX 9:CAN2_TX",
    "PB7": "2:TIM4_CH2 4:I2C1_SDA 7:USART1_RX",
    "PB8": "2:TIM4_CH3 3:TIM10_CH1 4:I2C1_SCL 9:CAN1_RX",
    "PB9": "2:TIM4_CH4 3:TIM11_CH1 4:I2C1_SDA 5:SPI2_NSS 9:CAN1_TX",
    "PB10": "1:TIM2_CH3 4:I2C2_SCL 5:SPI2_SCK 7:USART3_TX",
    "PB11": "1:TIM2_CH4 4:I2C2_SDA 7:USART3_RX",
    "PB12": "1:TIM1_BKIN 4:I2C2_SMBA 5:SPI2_NSS 7:USART3_CK 9:CAN2_RX",
    "PB13": "1:TIM1_CH1N 5:SPI2_SCK 7:USART3_CTS 9:CAN2_TX",
    "PB14": "1:TIM1_CH2N 3:TIM8_CH2N 5:SPI2_MISO 7:USART3_RTS 9:TIM12_CH1",
    "PB15": "1:TIM1_CH3N 3:TIM8_CH3N 5:SPI2_MOSI 9:TIM12_CH2",
    "PC0": "",
    "PC1": "",
    "PC2": "5:SPI2_MISO",
    "PC3": "5:SPI2_MOSI",
    "PC4": "",
    "PC5": "",
    "PC6": "2:TIM3_CH1 3:TIM8_CH1 8:USART6_TX",
    "PC7": "2:TIM3_CH2 3:TIM8_CH2 8:USART6_RX",
    "PC8": "2:TIM3_CH3 3:TIM8_CH3 8:USART6_CK",
    "PC9": "2:TIM3_CH4 3:TIM8_CH4 4:I2C3_SDA",
    "PC10": "6:SPI3_SCK 7:USART3_TX 8:UART4_TX",
    "PC11": "6:SPI3_MISO 7:USART3_RX 8:UART4_RX",
    "PC12": "6:SPI3_MOSI 7:USART3_CK 8:UART5_TX",
    "PC13": "",
    "PC14": "",
    "PC15": "",
    "PD2": "2:TIM3_ETR 8:UART5_RX",
    "PH0": "",
    "PH1": "",
}

# DS8626 Table 7, additional functions: ADC inputs of the LQFP64 pads.
_ADC_TABLE = {
    "PA0": "ADC123_IN0", "PA1": "ADC123_IN1", "PA2": "ADC123_IN2", "PA3": "ADC123_IN3",
    "PA4": "ADC12_IN4", "PA5": "ADC12_IN5", "PA6": "ADC12_IN6", "PA7": "ADC12_IN7",
    "PB0": "ADC12_IN8", "PB1": "ADC12_IN9", "PC0": "ADC123_IN10", "PC1": "ADC123_IN11",
    "PC2": "ADC123_IN12", "PC3": "ADC123_IN13", "PC4": "ADC123_IN14", "PC5": "ADC123_IN15",
}

MODES = {"analog": "PORT_PIN_ANALOG", "af": "PORT_PIN_AF", "output": "PORT_PIN_OUTPUT",
         "input": "PORT_PIN_INPUT", "exti": "PORT_PIN_EXTI"}
PULLS = {"none": 0, "up": 1, "down": 2}            # GPIOx_PUPDR encoding, RM0090 8.4.4
SPEEDS = {"low": 0, "medium": 1, "fast": 2, "high": 3}  # GPIOx_OSPEEDR, RM0090 8.4.3
EDGES = {"rising": 1, "falling": 2, "both": 3}
PIN_KEYS = {"pad", "signal", "mode", "function", "af", "pull", "init", "speed", "edge", "doc"}


class PinmapError(Exception):
    """A pin map that cannot describe a real board; the message says where."""


@dataclass(frozen=True)
class Pin:
    pad: str
    signal: str
    mode: str
    function: str
    af: int
    pull: str
    init: int
    speed: str
    edge: str
    doc: str

    @property
    def port(self) -> int:
        return ord(self.pad[1]) - ord("A")

    @property
    def number(self) -> int:
        return int(self.pad[2:])


def _af_of(pad: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in _AF_TABLE[pad].split():
        num, func = item.split(":")
        out[func] = int(num)
    return out


def _pin(i: int, raw: object) -> Pin:
    where = f"pin #{i + 1}"
    if not isinstance(raw, dict):
        raise PinmapError(f"{where}: a [[pin]] must be a table")
    unknown = set(raw) - PIN_KEYS
    if unknown:
        raise PinmapError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    for key in ("pad", "signal", "mode", "doc"):
        if not isinstance(raw.get(key), str) or not raw[key]:
            raise PinmapError(f"{where}: '{key}' is required and must be a non-empty string")
    pad, signal, mode = raw["pad"], raw["signal"], raw["mode"]
    where = f"pin {signal} ({pad})"
    if pad not in _AF_TABLE:
        raise PinmapError(f"{where}: no pad {pad} on the LQFP64 STM32F405")
    if not signal.isidentifier() or signal.upper() != signal:
        raise PinmapError(f"{where}: signal must be an upper-case C identifier")
    if mode not in MODES:
        raise PinmapError(f"{where}: mode '{mode}' is not one of {', '.join(MODES)}")
    pull = raw.get("pull", "none")
    if pull not in PULLS:
        raise PinmapError(f"{where}: pull '{pull}' is not one of {', '.join(PULLS)}")
    speed = raw.get("speed", "low")
    if speed not in SPEEDS:
        raise PinmapError(f"{where}: speed '{speed}' is not one of {', '.join(SPEEDS)}")
    function = raw.get("function", "")
    af = raw.get("af", 0)
    init = raw.get("init", 0)
    edge = raw.get("edge", "")
    if mode == "af":
        if not isinstance(af, int) or isinstance(af, bool) or not 0 <= af <= 15:
            raise PinmapError(f"{where}: 'af' must be an integer 0..15")
        table = _af_of(pad)
        if function not in table:
            have = ", ".join(f"{f} (AF{n})" for f, n in table.items()) or "none"
            raise PinmapError(
                f"{where}: DS8626 Table 9 has no {function or '(missing function)'} on {pad};"
                f" it has: {have}")
        if table[function] != af:
            raise PinmapError(
                f"{where}: {function} is AF{table[function]} on {pad} (DS8626 Table 9), not AF{af}")
    elif "af" in raw:
        raise PinmapError(f"{where}: 'af' only applies to mode af")
    if mode == "analog":
        if _ADC_TABLE.get(pad) != function:
            raise PinmapError(
                f"{where}: {pad} is {_ADC_TABLE.get(pad, 'no ADC input')} (DS8626 Table 7),"
                f" not {function or '(missing function)'}")
    elif mode != "af" and function:
        raise PinmapError(f"{where}: 'function' only applies to modes af and analog")
    if mode == "output":
        if init not in (0, 1) or isinstance(init, bool):
            raise PinmapError(f"{where}: 'init' must be 0 or 1")
    elif "init" in raw:
        raise PinmapError(f"{where}: 'init' only applies to mode output")
    if mode == "exti":
        if edge not in EDGES:
            raise PinmapError(f"{where}: exti needs 'edge' = one of {', '.join(EDGES)}")
    elif edge:
        raise PinmapError(f"{where}: 'edge' only applies to mode exti")
    return Pin(pad, signal, mode, function, int(af), pull, int(init), speed, edge, raw["doc"])


def load(path: Path = PINMAP) -> tuple[dict[str, object], list[Pin], list[str]]:
    """Parse and check the pin map; returns (board table, pins, hal order)."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise PinmapError(f"{path}: cannot read: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise PinmapError(f"{path}: {e}") from e
    board = data.get("board")
    if not isinstance(board, dict) or board.get("package") != "LQFP64":
        raise PinmapError(f"{path}: [board] must say package = \"LQFP64\"")
    pins = [_pin(i, raw) for i, raw in enumerate(data.get("pin", []))]
    seen_pad: dict[str, str] = {}
    seen_sig: set[str] = set()
    exti_lines: dict[int, str] = {}
    for p in pins:
        if p.pad in seen_pad:
            raise PinmapError(f"pin {p.signal}: pad {p.pad} is already {seen_pad[p.pad]}")
        if p.signal in seen_sig:
            raise PinmapError(f"pin {p.signal} ({p.pad}): signal defined twice")
        seen_pad[p.pad] = p.signal
        seen_sig.add(p.signal)
        if p.mode == "exti":
            if p.number in exti_lines:
                raise PinmapError(
                    f"pin {p.signal} ({p.pad}): EXTI line {p.number} is already"
                    f" {exti_lines[p.number]} (RM0090 12.2.5: one port per line)")
            exti_lines[p.number] = p.signal
    for r in data.get("reserved", []):
        pad = r.get("pad") if isinstance(r, dict) else None
        if pad not in _AF_TABLE or not r.get("why"):
            raise PinmapError(f"reserved pad {pad!r}: needs a valid pad and a 'why'")
        if pad in seen_pad:
            raise PinmapError(f"pin {seen_pad[pad]}: pad {pad} is reserved ({r['why']})")
    hal = data.get("hal", {}).get("pins")
    if not isinstance(hal, list) or not hal:
        raise PinmapError(f"{path}: [hal] pins = [...] is required")
    by_sig = {p.signal: p for p in pins}
    for name in hal:
        logical = by_sig.get(name)
        if logical is None:
            raise PinmapError(f"[hal] pins: {name} is not a signal of any [[pin]]")
        if logical.mode not in ("output", "input"):
            raise PinmapError(
                f"[hal] pins: {name} is mode {logical.mode}; only GPIO pins are logical")
    if len(set(hal)) != len(hal):
        raise PinmapError("[hal] pins: a name is listed twice")
    _check_groups(by_sig)
    return board, pins, hal


def _timer_of(p: Pin) -> tuple[int, int]:
    tim, ch = p.function.split("_")
    return int(tim[3:]), int(ch[2:])


def _check_groups(by_sig: dict[str, Pin]) -> None:
    """The port's fixed peripheral roles: PWM groups share a timer, and so on."""
    need = {"HOST_TX": "USART1_TX", "HOST_RX": "USART1_RX"}
    for sig, func in need.items():
        if sig not in by_sig or by_sig[sig].function != func:
            raise PinmapError(f"{sig} must be {func}: the ROM bootloader talks there (AN2606)")
    for group, chans in ((0, range(0, 4)), (1, range(4, 8))):
        timers = set()
        for c in chans:
            p = by_sig.get(f"PWM{c}")
            if p is None or not p.function.startswith("TIM") or "_CH" not in p.function:
                raise PinmapError(f"PWM{c} must be a timer channel (group {group})")
            timers.add(_timer_of(p)[0])
        if len(timers) != 1:
            raise PinmapError(
                f"PWM group {group} spans timers {sorted(timers)}: one timer per group")
    for sig in ("RPM0", "RPM1", "SONAR_PW", "PPM"):
        p = by_sig.get(sig)
        if p is None or "_CH" not in p.function or p.function.endswith("N"):
            raise PinmapError(f"{sig} must be a timer capture channel")
        if _timer_of(p)[0] not in (2, 5):
            raise PinmapError(f"{sig}: capture needs a 32-bit timer (TIM2 or TIM5, RM0090 18.1)")


def _c_str(s: str) -> str:
    return s.replace("\\", "\\\\").replace("*/", "* /")


def render(pins: list[Pin], hal: list[str]) -> dict[Path, str]:
    """Every generated file's text."""
    by_sig = {p.signal: p for p in pins}
    head = "/* Generated by hardware/gen_pins.py from hardware/pinmap.toml: do not edit. */\n"
    hal_h = [head, "/* Logical GPIO pins: the names drivers use. Which pad each one is lives",
             " * in the pin map, and the STM32 port's table pins_gen.c. */",
             "#ifndef HAL_PINS_H", "#define HAL_PINS_H", "", "typedef enum {"]
    for i, name in enumerate(hal):
        p = by_sig[name]
        init = " = 0" if i == 0 else ""
        hal_h.append(f"    HAL_PIN_{name}{init}, /* {p.pad}: {_c_str(p.doc)} */")
    hal_h += ["    HAL_PIN_COUNT", "} hal_pin;", "", "#endif /* HAL_PINS_H */", ""]

    ph = [head, "/* The STM32F405 port's pad table. Included only by the port. */",
          "#ifndef PINS_GEN_H", "#define PINS_GEN_H", "", "#include <stddef.h>",
          "#include <stdint.h>", "", "#include \"hal_pins.h\"", "",
          "enum { PORT_PIN_ANALOG, PORT_PIN_AF, PORT_PIN_OUTPUT, PORT_PIN_INPUT, PORT_PIN_EXTI };",
          "",
          "typedef struct {",
          "    uint8_t port;  /* 0 = GPIOA, 1 = GPIOB, ... */",
          "    uint8_t pin;   /* 0..15 */",
          "    uint8_t mode;  /* PORT_PIN_* */",
          "    uint8_t af;    /* alternate function number (DS8626 Table 9) */",
          "    uint8_t pull;  /* GPIOx_PUPDR value */",
          "    uint8_t speed; /* GPIOx_OSPEEDR value */",
          "    uint8_t init;  /* output level from reset */",
          "    uint8_t edge;  /* EXTI: bit0 rising, bit1 falling */",
          "} port_pin;", "",
          "extern const port_pin port_pins[];",
          "extern const size_t port_pins_count;",
          "extern const port_pin port_hal_pins[HAL_PIN_COUNT];", ""]
    for p in pins:
        ph.append(f"#define PIN_{p.signal}_PORT {p.port}u")
        ph.append(f"#define PIN_{p.signal}_PIN {p.number}u")
        if p.mode in ("af", "analog") and "_CH" in p.function and p.function.startswith("TIM"):
            tim, ch = _timer_of(p)
            ph.append(f"#define PIN_{p.signal}_TIM {tim}u")
            ph.append(f"#define PIN_{p.signal}_CH {ch}u")
        if p.mode == "analog":
            ph.append(f"#define PIN_{p.signal}_ADC_CH {int(p.function.split('_IN')[1])}u")
        if p.mode == "exti":
            edge = EDGES[p.edge]
            ph.append(f"#define PIN_{p.signal}_EDGE {edge}u /* bit0 rising, bit1 falling */")
    pwm = [by_sig[f"PWM{c}"] for c in range(8)]
    ph += ["", "/* PWM outputs: {timer number, channel 1..4}, in output order. */",
           "#define PORT_PWM_MAP { " + ", ".join(f"{{{_timer_of(p)[0]}u, {_timer_of(p)[1]}u}}"
                                                for p in pwm) + " }",
           "#define PORT_PWM_GROUP0_TIM " + f"{_timer_of(pwm[0])[0]}u",
           "#define PORT_PWM_GROUP1_TIM " + f"{_timer_of(pwm[4])[0]}u",
           "", "#endif /* PINS_GEN_H */", ""]

    pc = [head, "#include \"pins_gen.h\"", "", "const port_pin port_pins[] = {"]
    for p in pins:
        what = p.function or p.mode
        pc.append(f"    {{{p.port}u, {p.number:2d}u, {MODES[p.mode]}, {p.af}u, {PULLS[p.pull]}u,"
                  f" {SPEEDS[p.speed]}u, {p.init}u, {EDGES.get(p.edge, 0)}u}},"
                  f" /* {p.pad} {p.signal}: {what} */")
    pc += ["};", "", "const size_t port_pins_count = sizeof port_pins / sizeof port_pins[0];", "",
           "const port_pin port_hal_pins[HAL_PIN_COUNT] = {"]
    for name in hal:
        p = by_sig[name]
        pc.append(f"    [HAL_PIN_{name}] = {{{p.port}u, {p.number:2d}u, {MODES[p.mode]}, 0u,"
                  f" {PULLS[p.pull]}u, {SPEEDS[p.speed]}u, {p.init}u, 0u}}, /* {p.pad} */")
    pc += ["};", ""]
    return {OUT_HAL: "\n".join(hal_h), OUT_PORT_H: "\n".join(ph), OUT_PORT_C: "\n".join(pc)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if an output is stale")
    ap.add_argument("--pinmap", type=Path, default=PINMAP, help="pin map to read")
    args = ap.parse_args(argv)
    try:
        _, pins, hal = load(args.pinmap)
    except PinmapError as e:
        print(f"gen_pins: error: {e}", file=sys.stderr)
        return 2
    stale = 0
    for path, text in render(pins, hal).items():
        old = path.read_text(encoding="utf-8") if path.exists() else None
        if old == text:
            continue
        rel = path.relative_to(ROOT)
        if args.check:
            print(f"gen_pins: {rel} is stale: run python3 hardware/gen_pins.py", file=sys.stderr)
            stale += 1
        else:
            path.write_text(text, encoding="utf-8")
            print(f"gen_pins: wrote {rel}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
