"""A fixed IIR acceleration feedforward for the HDD servo bench, written against its protocol only.

Imports nothing of the bench: rclpy, standard messages, the standard library.  Lockstep:
the measured base acceleration of sample k (``/accel_pair/base_accel``, ``accel.angular.z``)
in, the command of the same sample k (``/<node name>/command``, ``vector.x`` [V]) out, stamped
k Ts.  The filter is a transposed direct form II section, stepped in plain Python floats in the
same arithmetic order as the bench's own feedforward, so the commands are bit-identical.

    ROS_DOMAIN_ID=N python foreign_iir_node.py --ros-args -p use_sim_time:=true

and declare it in the campaign as an external controller (``external_controllers: foreign_iir:
{inputs: [{signal: base_accel_meas}], command: u_foreign, parameters: {b: [...], a: [...]}}``);
the bench then sets b and a and drives its lifecycle in a ``--mode processes`` run.
"""
import os

import rclpy
from geometry_msgs.msg import AccelStamped, Vector3Stamped
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

INPUT_TOPIC = '/accel_pair/base_accel'
FRAME_ID = 'drive'     # the bench decodes with a fixed layout: another frame_id fails the run


class ForeignIirNode(LifecycleNode):

    def __init__(self):
        super().__init__('foreign_iir')
        # everything the bench sets through /<node>/set_parameters must be declared
        self.declare_parameter('sample_time_s', 50e-6)
        self.declare_parameter('b', Parameter.Type.DOUBLE_ARRAY)   # a typed [] would be a byte array
        self.declare_parameter('a', Parameter.Type.DOUBLE_ARRAY)
        self.declare_parameter('run.samples', 0)
        self.declare_parameter('run.window', 1)
        self.declare_parameter('run.controllers', ['servo'])
        self.declare_parameter('run.excitation', 'base')
        self.pub = self.sub = None
        self.active = False

    def on_configure(self, state):
        try:
            b = [float(v) for v in self.get_parameter('b').value]
            a = [float(v) for v in self.get_parameter('a').value]
        except Exception:   # ParameterUninitializedException, or a value that is not a list
            b = a = []
        if not b or not a or a[0] == 0.0:
            self.get_logger().error('configure refused: b and a must be set (a[0] != 0)')
            return TransitionCallbackReturn.FAILURE
        n = max(len(b), len(a))      # zero-padded to one length, then normalised by a[0]
        self.b = [v / a[0] for v in b + [0.0] * (n - len(b))]
        self.a = [v / a[0] for v in a + [0.0] * (n - len(a))]
        self.z = [0.0] * (n - 1)
        self.ts_ns = int(round(self.get_parameter('sample_time_s').value * 1e9))
        self.samples = self.get_parameter('run.samples').value
        window = max(1, self.get_parameter('run.window').value)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(16, 2 * window + 8),
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.k = 0
        self.pub = self.create_publisher(Vector3Stamped, f'/{self.get_name()}/command', qos)
        self.sub = self.create_subscription(AccelStamped, INPUT_TOPIC, self.on_accel, qos)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self.active = False
        self.drop()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self.active = False
        self.drop()
        return TransitionCallbackReturn.SUCCESS

    def drop(self):
        """Forget the topics and the filter state: the next run starts fresh."""
        if self.pub is not None:
            self.destroy_publisher(self.pub)
            self.destroy_subscription(self.sub)
        self.pub = self.sub = None
        self.b = self.a = self.z = None

    def step(self, x):
        """One sample through b/a (transposed direct form II), state z updated in place."""
        b, a, z = self.b, self.a, self.z
        n = len(z)
        y = b[0] * x + (z[0] if n else 0.0)
        for i in range(n - 1):
            z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * y
        if n:
            z[n - 1] = b[n] * x - a[n] * y
        return y

    def on_accel(self, msg):
        if not self.active:
            return
        t = msg.header.stamp
        k = (t.sec * 1_000_000_000 + t.nanosec) // self.ts_ns
        if k != self.k:
            self.get_logger().error(f'{INPUT_TOPIC}: sample {k} while expecting {self.k}')
            return
        u = self.step(float(msg.accel.angular.z))
        self.k += 1
        if k < self.samples:
            out = Vector3Stamped()
            out.header.stamp.sec, out.header.stamp.nanosec = divmod(k * self.ts_ns, 1_000_000_000)
            out.header.frame_id = FRAME_ID
            out.vector.x = u
            self.pub.publish(out)


def main(args=None):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init(args=args)
    node = None
    try:
        node = ForeignIirNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
