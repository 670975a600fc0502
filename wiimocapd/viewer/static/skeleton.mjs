// The wiimocapd skeleton helper for JavaScript (browsers and Node), no dependencies.
// The same maths as the Python client (wiimocapd/client.py, docs/wire-format.md "T-pose rest"):
// forward kinematics R[i] = R[parent] * q[i], p[i] = p[parent] + R[parent] * offsets[i], and
// rotations relative to the T-pose D[i] = R[i] * conj(T[i]), L[i] = conj(D[parent]) * D[i].
// Quaternions are [w, x, y, z] arrays. Used by the viewer page and tools/clients/node.

export function qmul(a, b) {
  return [a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]];
}

export function qconj(q) { return [q[0], -q[1], -q[2], -q[3]]; }

export function qnormalize(q) {
  const n = Math.hypot(q[0], q[1], q[2], q[3]);
  return n === 0 ? [1, 0, 0, 0] : q.map((c) => c / n);
}

export function qrot(q, v) {
  const [w, x, y, z] = q;
  const cx = y * v[2] - z * v[1], cy = z * v[0] - x * v[2], cz = x * v[1] - y * v[0];
  return [v[0] + 2 * (w * cx + y * cz - z * cy),
          v[1] + 2 * (w * cy + z * cx - x * cz),
          v[2] + 2 * (w * cz + x * cy - y * cx)];
}

export function qangleDeg(q) {
  return 2 * Math.acos(Math.min(1, Math.abs(q[0]) / Math.hypot(q[0], q[1], q[2], q[3]))) * 180 / Math.PI;
}

const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];

export class StreamSkeleton {
  /** From a decoded `skeleton` message; throws Error naming the key when it is malformed. */
  static fromMessage(msg) {
    const n = Array.isArray(msg.joints) ? msg.joints.length : 0;
    if (n === 0 || n > 256) throw new Error("skeleton.joints: expected 1..256 joint names");
    const rows = (key, width, optional) => {
      const v = msg[key];
      if (v === undefined || v === null) {
        if (optional) return new Array(n).fill(null);
        throw new Error(`skeleton.${key}: missing`);
      }
      if (!Array.isArray(v) || v.length !== n) throw new Error(`skeleton.${key}: expected ${n} rows`);
      return v.map((r, i) => {
        if (r === null && optional) return null;
        if (!Array.isArray(r) || r.length !== width || !r.every(Number.isFinite)) {
          throw new Error(`skeleton.${key}[${i}]: expected ${width} finite numbers`);
        }
        return r;
      });
    };
    const parents = msg.parents;
    if (!Array.isArray(parents) || parents.length !== n || parents[0] !== -1
        || parents.some((p, i) => i > 0 && !(Number.isInteger(p) && p >= 0 && p < i))) {
      throw new Error("skeleton.parents: expected -1 for joint 0, then earlier indices");
    }
    return new StreamSkeleton(msg, rows("offsets", 3, false),
      rows("rest_rotations", 4, true).map((r) => (r ? qnormalize(r) : [1, 0, 0, 0])),
      rows("end_sites", 3, true));
  }

  constructor(msg, offsets, rest, ends) {
    this.joints = msg.joints;
    this.parents = msg.parents;
    this.jointsVersion = msg.joints_version;
    this.rest = msg.rest || "tpose";
    this.offsets = offsets;
    this.restRotations = rest;
    this.endSites = ends;
    this.humanoid = Array.isArray(msg.humanoid) ? msg.humanoid : new Array(offsets.length).fill(null);
    this.restWorld = [];
    this.tposeOffsets = [];
    this.parents.forEach((p, i) => {
      this.restWorld.push(p < 0 ? rest[i] : qnormalize(qmul(this.restWorld[p], rest[i])));
      this.tposeOffsets.push(p < 0 ? offsets[i].slice() : qrot(this.restWorld[p], offsets[i]));
    });
  }

  /** World positions and rotations of every joint (root at its rest offset, no heading). */
  world(quat) {
    if (quat.length !== this.joints.length) throw new Error("pose.quat: wrong joint count");
    const positions = [], rotations = [];
    this.parents.forEach((p, i) => {
      if (p < 0) { rotations.push(quat[i]); positions.push(this.offsets[i].slice()); }
      else {
        rotations.push(qmul(rotations[p], quat[i]));
        positions.push(add(positions[p], qrot(rotations[p], this.offsets[i])));
      }
    });
    return { positions, rotations };
  }

  /** World position of each joint's end site (head top, fingertips, toes), null without one. */
  endPoints(positions, rotations) {
    return this.endSites.map((e, i) => (e ? add(positions[i], qrot(rotations[i], e)) : null));
  }

  /** Forward kinematics standing on the floor (the lowest foot point at y = 0, the hips above
   *  the origin), scaled: {positions, rotations, ends}. */
  grounded(quat, scale = 1) {
    const { positions, rotations } = this.world(quat);
    const ends = this.endPoints(positions, rotations);
    let floor = Infinity;
    this.humanoid.forEach((h, i) => {
      if (h && h.endsWith("Foot")) floor = Math.min(floor, positions[i][1], ends[i] ? ends[i][1] : Infinity);
    });
    if (!Number.isFinite(floor)) floor = Math.min(...positions.map((p) => p[1]));
    const [x0, z0] = [positions[0][0], positions[0][2]];
    const place = (p) => [(p[0] - x0) * scale, (p[1] - floor) * scale, (p[2] - z0) * scale];
    return { positions: positions.map(place), rotations, ends: ends.map((e) => (e ? place(e) : null)) };
  }

  /** Each joint's world rotation relative to its T-pose orientation. */
  tposeWorld(quat) {
    if (this.rest !== "tpose") throw new Error("skeleton.rest is 'bind': no T-pose to relate to");
    const { rotations } = this.world(quat);
    return rotations.map((r, i) => qnormalize(qmul(r, qconj(this.restWorld[i]))));
  }

  /** Local rotations relative to the T-pose, for a humanoid rig with identity rest rotations. */
  tposeLocal(quat) {
    const d = this.tposeWorld(quat);
    return this.parents.map((p, i) => (p < 0 ? d[i] : qnormalize(qmul(qconj(d[p]), d[i]))));
  }

  /** tposeLocal keyed by humanoid bone name (Unity HumanBodyBones). */
  humanoidPose(quat) {
    const local = this.tposeLocal(quat), out = {};
    this.humanoid.forEach((h, i) => { if (h) out[h] = local[i]; });
    return out;
  }
}
