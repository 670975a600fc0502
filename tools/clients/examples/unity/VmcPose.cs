// wiimocapd -> Unity through the VMC protocol: the part without UnityEngine (OSC parsing and the
// bone hierarchy), so it compiles and is tested outside Unity (tests/apps/test_examples.py).
// The daemon sends, per frame, /VMC/Ext/Bone/Pos (name, px, py, pz, qx, qy, qz, qw): each
// humanoid bone's rotation relative to its T-pose, local to its parent below, in Unity axes.
// MIT licence, like the rest of wiimocapd.
using System;
using System.Collections.Generic;
using System.Text;

namespace Wiimocapd.Vmc
{
    /// <summary>A quaternion (x, y, z, w) as Unity orders it; Hamilton product.</summary>
    public struct Q4
    {
        public double X, Y, Z, W;
        public Q4(double x, double y, double z, double w) { X = x; Y = y; Z = z; W = w; }
        public static readonly Q4 Identity = new Q4(0, 0, 0, 1);
        public static Q4 operator *(Q4 a, Q4 b) => new Q4(
            a.W * b.X + a.X * b.W + a.Y * b.Z - a.Z * b.Y,
            a.W * b.Y - a.X * b.Z + a.Y * b.W + a.Z * b.X,
            a.W * b.Z + a.X * b.Y - a.Y * b.X + a.Z * b.W,
            a.W * b.W - a.X * b.X - a.Y * b.Y - a.Z * b.Z);
        public override string ToString() => $"{X:R} {Y:R} {Z:R} {W:R}";
    }

    public sealed class OscMessage
    {
        public string Address = "";
        public List<object> Args = new List<object>();
    }

    /// <summary>OSC 1.0 datagrams (a message or a bundle of them) -> messages; bounds-checked.</summary>
    public static class Osc
    {
        public static List<OscMessage> Parse(byte[] data)
        {
            var outList = new List<OscMessage>();
            Parse(data, 0, data.Length, outList, 0);
            return outList;
        }

        static void Parse(byte[] d, int start, int end, List<OscMessage> outList, int depth)
        {
            if (depth > 8) throw new FormatException("OSC bundles nested too deeply");
            if (end - start >= 16 && Encoding.ASCII.GetString(d, start, 8) == "#bundle\0")
            {
                int i = start + 16; // "#bundle\0" and the 8-byte time tag
                while (i + 4 <= end)
                {
                    int size = ReadInt(d, i); i += 4;
                    if (size < 0 || i + size > end) throw new FormatException("OSC bundle element overruns");
                    Parse(d, i, i + size, outList, depth + 1);
                    i += size;
                }
                return;
            }
            int p = start;
            var msg = new OscMessage { Address = ReadString(d, ref p, end) };
            string tags = ReadString(d, ref p, end);
            if (!tags.StartsWith(",")) throw new FormatException("OSC type tags missing");
            foreach (char t in tags.Substring(1))
            {
                switch (t)
                {
                    case 'i': Need(p, 4, end); msg.Args.Add(ReadInt(d, p)); p += 4; break;
                    case 'f': Need(p, 4, end); msg.Args.Add(ReadFloat(d, p)); p += 4; break;
                    case 's': msg.Args.Add(ReadString(d, ref p, end)); break;
                    case 'T': msg.Args.Add(true); break;
                    case 'F': msg.Args.Add(false); break;
                    default: throw new FormatException($"OSC type '{t}' not handled");
                }
            }
            outList.Add(msg);
        }

        static void Need(int p, int n, int end) { if (p + n > end) throw new FormatException("OSC message truncated"); }

        static int ReadInt(byte[] d, int p) => (d[p] << 24) | (d[p + 1] << 16) | (d[p + 2] << 8) | d[p + 3];

        static float ReadFloat(byte[] d, int p)
        {
            var b = new byte[] { d[p + 3], d[p + 2], d[p + 1], d[p] };
            if (!BitConverter.IsLittleEndian) Array.Reverse(b);
            return BitConverter.ToSingle(b, 0);
        }

        static string ReadString(byte[] d, ref int p, int end)
        {
            int z = Array.IndexOf(d, (byte)0, p, end - p);
            if (z < 0) throw new FormatException("OSC string not terminated");
            string s = Encoding.UTF8.GetString(d, p, z - p);
            p = (z + 4) & ~3;
            return s;
        }
    }

    /// <summary>The bones of one frame: T-pose-relative local rotations, composed to world deltas.</summary>
    public sealed class VmcPose
    {
        /// <summary>Each bone's parent in the hierarchy the daemon's local rotations refer to.</summary>
        public static readonly Dictionary<string, string> Parent = new Dictionary<string, string>
        {
            ["Spine"] = "Hips", ["Chest"] = "Spine", ["Neck"] = "Chest", ["Head"] = "Neck",
            ["LeftShoulder"] = "Chest", ["LeftUpperArm"] = "LeftShoulder",
            ["LeftLowerArm"] = "LeftUpperArm", ["LeftHand"] = "LeftLowerArm",
            ["RightShoulder"] = "Chest", ["RightUpperArm"] = "RightShoulder",
            ["RightLowerArm"] = "RightUpperArm", ["RightHand"] = "RightLowerArm",
            ["LeftUpperLeg"] = "Hips", ["LeftLowerLeg"] = "LeftUpperLeg", ["LeftFoot"] = "LeftLowerLeg",
            ["RightUpperLeg"] = "Hips", ["RightLowerLeg"] = "RightUpperLeg", ["RightFoot"] = "RightLowerLeg",
        };

        public readonly Dictionary<string, Q4> Local = new Dictionary<string, Q4>();
        public readonly Dictionary<string, double[]> Position = new Dictionary<string, double[]>();
        public bool Tracking;
        public double Time;

        /// <summary>Take the bones of one datagram (a frame may come in two).</summary>
        public void Add(IEnumerable<OscMessage> messages)
        {
            foreach (var m in messages)
            {
                if (m.Address == "/VMC/Ext/Bone/Pos" && m.Args.Count == 8 && m.Args[0] is string name)
                {
                    var f = new double[7];
                    for (int k = 0; k < 7; k++) f[k] = Convert.ToDouble(m.Args[k + 1]);
                    Position[name] = new[] { f[0], f[1], f[2] };
                    Local[name] = new Q4(f[3], f[4], f[5], f[6]);
                }
                else if (m.Address == "/VMC/Ext/OK" && m.Args.Count >= 1)
                    Tracking = m.Args.Count < 4 || (int)m.Args[3] == 1;
                else if (m.Address == "/VMC/Ext/T" && m.Args.Count == 1)
                    Time = Convert.ToDouble(m.Args[0]);
            }
        }

        /// <summary>A snapshot (the receiving thread keeps adding to the original).</summary>
        public VmcPose Copy()
        {
            var c = new VmcPose { Tracking = Tracking, Time = Time };
            foreach (var kv in Local) c.Local[kv.Key] = kv.Value;
            foreach (var kv in Position) c.Position[kv.Key] = kv.Value;
            return c;
        }

        /// <summary>The bone's world rotation away from its T-pose (identity in the T-pose):
        /// for a rig that is not normalised, bone.rotation = root.rotation * WorldDelta * restWorld.</summary>
        public Q4 WorldDelta(string bone)
        {
            Q4 q = Local.TryGetValue(bone, out var l) ? l : Q4.Identity;
            return Parent.TryGetValue(bone, out var p) ? WorldDelta(p) * q : q;
        }
    }
}
