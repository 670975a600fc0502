#!/usr/bin/env node
// Example wiimocapd client: subscribe to pose + skeleton, print the rate and the first joint.
// Usage: node listen.mjs [--endpoint tcp://127.0.0.1:5556] [--count N] [--seconds S]
//                        [--topics pose,skeleton] [--server-key Z85 (CURVE)]
// Wire format: docs/wire-format.md (two frames: ASCII topic, msgpack map with "v": 1).
import { Subscriber, curveKeyPair } from "zeromq";
import { decode } from "@msgpack/msgpack";
import { StreamSkeleton, qangleDeg } from "./skeleton.mjs";

const WIRE_VERSION = 1;

function parseArgs(argv) {
  const opts = { endpoint: "tcp://127.0.0.1:5556", count: Infinity, seconds: Infinity,
                 topics: ["pose", "skeleton"], serverKey: null };
  for (let i = 0; i < argv.length; i++) {
    const [flag, value] = [argv[i], argv[i + 1]];
    switch (flag) {
      case "--endpoint": opts.endpoint = value; i++; break;
      case "--count": opts.count = Number(value); i++; break;
      case "--seconds": opts.seconds = Number(value); i++; break;
      case "--topics": opts.topics = value.split(","); i++; break;
      case "--server-key": opts.serverKey = value; i++; break;
      case "-h": case "--help":
        console.log("node listen.mjs [--endpoint E] [--count N] [--seconds S] [--topics a,b] [--server-key K]");
        process.exit(0);
      default:
        console.error(`unknown argument ${flag}`); process.exit(2);
    }
  }
  return opts;
}

const opts = parseArgs(process.argv.slice(2));
// receiveHighWaterMark small: a game wants the newest pose, not a backlog
const sock = new Subscriber({ receiveHighWaterMark: 100, linger: 0 });
if (opts.serverKey) {
  const { publicKey, secretKey } = curveKeyPair(); // ephemeral client key (server may allow-list)
  Object.assign(sock, { curveServerKey: opts.serverKey, curvePublicKey: publicKey,
                        curveSecretKey: secretKey });
}
sock.connect(opts.endpoint);
for (const t of opts.topics) sock.subscribe(t); // ZeroMQ prefix match on the topic frame

let skeleton = null;
let body = null; // StreamSkeleton: forward kinematics and T-pose-relative rotations
let received = 0;
let poses = 0;
let windowStart = performance.now();
let windowPoses = 0;
const deadline = performance.now() + opts.seconds * 1000;
const timer = Number.isFinite(opts.seconds)
  ? setTimeout(() => sock.close(), opts.seconds * 1000) : null;

try {
  for await (const [topicBuf, bodyBuf] of sock) {
    const topic = topicBuf.toString("ascii");
    const msg = decode(bodyBuf);
    if (msg === null || typeof msg !== "object" || msg.v !== WIRE_VERSION) {
      console.error(`skipping ${topic}: wire version ${msg?.v}, this client speaks ${WIRE_VERSION}`);
      continue;
    }
    received++;
    if (topic === "skeleton") {
      if (skeleton?.joints_version !== msg.joints_version) {
        console.log(`skeleton v${msg.joints_version}: ${msg.joints.length} joints, ` +
                    `root ${msg.joints[0]}, up ${msg.up_axis}, ${msg.units}, ${msg.quat_order}`);
      }
      if (skeleton?.joints_version !== msg.joints_version) body = StreamSkeleton.fromMessage(msg);
      skeleton = msg;
    } else if (topic === "pose") {
      poses++;
      windowPoses++;
      const now = performance.now();
      const known = skeleton?.joints_version === msg.joints_version;
      if (poses === 1 || now - windowStart >= 1000) {
        const rate = poses === 1 ? "first" : `${((windowPoses * 1000) / (now - windowStart)).toFixed(1)} Hz`;
        const [w, x, y, z] = msg.quat[0];
        const name = known ? skeleton.joints[0] : "joint0 (no skeleton yet)";
        const latencyMs = (Date.now() / 1000 - msg.t_pub) * 1000;
        // a humanoid rig's bones take these: rotations relative to the T-pose, by bone name
        const bones = known && body.rest === "tpose" ? body.humanoidPose(msg.quat) : null;
        const thigh = bones?.LeftUpperLeg ? ` LeftUpperLeg ${qangleDeg(bones.LeftUpperLeg).toFixed(1)} deg from T-pose` : "";
        console.log(`pose seq=${msg.seq} ${rate} ${name}=[${w.toFixed(3)}, ` +
                    `${x.toFixed(3)}, ${y.toFixed(3)}, ${z.toFixed(3)}]${thigh} ` +
                    `latency=${latencyMs.toFixed(1)} ms flags=${msg.flags.join(",") || "-"}`);
        windowStart = now;
        windowPoses = 0;
      }
    }
    if (received >= opts.count || performance.now() >= deadline) break;
  }
} finally {
  if (timer) clearTimeout(timer);
  if (!sock.closed) sock.close();
}
console.log(`done: ${received} messages, ${poses} poses`);
