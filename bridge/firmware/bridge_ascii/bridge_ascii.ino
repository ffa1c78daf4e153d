// The bridge's ASCII line protocol on an Arduino (Uno, Nano, Mega: any board with the Servo
// library). Wire Servo1, Servo2 and Servo3 to the pins below, power the servos from their own
// supply (common ground with the Arduino), and start the bridge with
//   bridge --rig ascii:/dev/ttyACM0 --tracker udp:0.0.0.0:5005
//
// Protocol (115200 baud, 8N1, lines end with '\n'; see bridge/PROTOCOL.md):
//   bridge -> board   T <servo1_deg> <servo2_deg> <servo3_deg>     new targets
//   bridge -> board   P                                            a poll (every 100 ms)
//   board -> bridge   A <servo1_deg> <servo2_deg> <servo3_deg>     what was written, after clamping
//   board -> bridge   R                                            ready, nothing written yet
// Anything else is answered with "E <what>". The bridge shows the board disconnected when it
// has not answered for 0.5 s. The bridge clamps and rate-limits before it
// sends; the board clamps again to its own ranges, so a stray line cannot drive a servo past
// its end stops.
//
// Watchdog: when no valid line has arrived for HOLD_MS, the board keeps the servos where they
// are (it never moves on its own) and lights the LED, so a crashed bridge leaves the rig held.

#include <Servo.h>

const int PINS[3] = {9, 10, 11};
// Each servo's angle range (deg) and the pulse widths (us) at its two ends: the same numbers
// as the bridge's calibration file (bridge --calibration), for the board's own clamp.
const float DEG_MIN[3] = {-175.0, 5.0, 0.0};
const float DEG_MAX[3] = {85.0, 265.0, 88.0};
const float US_AT_MIN[3] = {574.1, 574.1, 1500.0};
const float US_AT_MAX[3] = {2425.9, 2425.9, 2477.8};
const unsigned long HOLD_MS = 500;

Servo servos[3];
float written[3];
bool attached = false;
unsigned long last_line_ms = 0;
char line[96];
int len = 0;

float clampf(float v, float lo, float hi) { return v < lo ? lo : (v > hi ? hi : v); }

void write_servo(int i, float deg) {
  deg = clampf(deg, DEG_MIN[i], DEG_MAX[i]);
  float us = US_AT_MIN[i] + (deg - DEG_MIN[i]) / (DEG_MAX[i] - DEG_MIN[i]) * (US_AT_MAX[i] - US_AT_MIN[i]);
  servos[i].writeMicroseconds((int)(us + 0.5));
  written[i] = deg;
}

void report() {
  if (!attached) {
    Serial.println("R");
    return;
  }
  Serial.print("A ");
  for (int i = 0; i < 3; i++) {
    Serial.print(written[i], 2);
    Serial.print(i < 2 ? ' ' : '\n');
  }
}

void handle(char *s) {
  float v[3];
  char *p = s;
  if (p[0] == 'P' && p[1] == 0) {
    last_line_ms = millis();
    report();
    return;
  }
  if (*p != 'T') {
    Serial.println("E expected T <servo1> <servo2> <servo3>");
    return;
  }
  p++;
  for (int i = 0; i < 3; i++) {
    char *end;
    v[i] = strtod(p, &end);
    if (end == p || isnan(v[i]) || isinf(v[i])) {
      Serial.println("E three numbers of degrees");
      return;
    }
    p = end;
  }
  if (!attached) {
    // Attach only once the first target is known: the servos do not jump at power-up.
    for (int i = 0; i < 3; i++) servos[i].attach(PINS[i]);
    attached = true;
  }
  for (int i = 0; i < 3; i++) write_servo(i, v[i]);
  last_line_ms = millis();
  report();
}

void setup() {
  Serial.begin(115200);
  pinMode(LED_BUILTIN, OUTPUT);
  // Opening the port resets an Uno: say it is up (the bridge also polls until it answers).
  Serial.println("R");
}

void loop() {
  while (Serial.available() > 0) {
    char c = Serial.read();
    if (c == '\n') {
      line[len] = 0;
      if (len > 0 && line[len - 1] == '\r') line[len - 1] = 0;
      handle(line);
      len = 0;
    } else if (len < (int)sizeof(line) - 1) {
      line[len++] = c;
    } else {
      // Too long: drop it whole.
      len = 0;
      Serial.println("E line too long");
    }
  }
  // Held: nothing is written while the bridge is silent; the LED says so.
  digitalWrite(LED_BUILTIN, attached && millis() - last_line_ms > HOLD_MS ? HIGH : LOW);
}
