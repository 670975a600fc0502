// wiimocapd -> a Unity humanoid, through the VMC protocol (run the daemon with --vmc).
// Put this and VmcPose.cs in Assets/, add the component to your avatar (an Animator with a
// humanoid Avatar), stand the avatar in its T-pose in the scene, press Play. Any humanoid rig
// works (the rest rotations are read at Start, so a model need not be normalised like a VRM).
// For VRM avatars, VSeeFace or EVMC4U also receive this stream directly.
// MIT licence, like the rest of wiimocapd.
using System;
using System.Collections.Generic;
using System.Net;
using System.Net.Sockets;
using System.Threading;
using UnityEngine;
using Wiimocapd.Vmc;

public class WiimocapdVmcReceiver : MonoBehaviour
{
    public int port = 39539;            // the daemon's --vmc target port
    public bool applyHipsHeight = true; // the Hips' height standing on the floor (no root motion)

    Animator animator;
    UdpClient udp;
    Thread thread;
    volatile bool running;
    readonly object gate = new object();
    VmcPose latest = new VmcPose();
    readonly Dictionary<HumanBodyBones, Quaternion> restWorld = new Dictionary<HumanBodyBones, Quaternion>();

    void Start()
    {
        animator = GetComponent<Animator>();
        foreach (HumanBodyBones b in Enum.GetValues(typeof(HumanBodyBones)))
        {
            if (b == HumanBodyBones.LastBone) continue;
            var t = animator.GetBoneTransform(b);
            if (t != null) restWorld[b] = Quaternion.Inverse(transform.rotation) * t.rotation;
        }
        udp = new UdpClient(new IPEndPoint(IPAddress.Loopback, port));
        running = true;
        thread = new Thread(Receive) { IsBackground = true };
        thread.Start();
    }

    void Receive()
    {
        var from = new IPEndPoint(IPAddress.Any, 0);
        while (running)
        {
            try
            {
                var messages = Osc.Parse(udp.Receive(ref from));
                lock (gate) latest.Add(messages);
            }
            catch (SocketException) { }
            catch (ObjectDisposedException) { return; }
            catch (FormatException) { } // a malformed datagram: skip it
        }
    }

    void LateUpdate()
    {
        VmcPose pose;
        lock (gate) pose = latest.Copy();
        foreach (var name in pose.Local.Keys)
        {
            if (!Enum.TryParse(name, out HumanBodyBones bone) || !restWorld.ContainsKey(bone)) continue;
            var d = pose.WorldDelta(name);
            var delta = new Quaternion((float)d.X, (float)d.Y, (float)d.Z, (float)d.W);
            animator.GetBoneTransform(bone).rotation = transform.rotation * delta * restWorld[bone];
        }
        if (applyHipsHeight && pose.Position.TryGetValue("Hips", out var hips))
        {
            var t = animator.GetBoneTransform(HumanBodyBones.Hips);
            var p = t.position;
            t.position = new Vector3(p.x, transform.position.y + (float)hips[1], p.z);
        }
    }

    void OnDestroy()
    {
        running = false;
        udp?.Close();
    }
}
