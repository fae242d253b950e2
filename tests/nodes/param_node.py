"""A real rclpy node for the CLI tests: one double parameter whose on-set callback refuses
negative values with a reason, a topic, and a service."""
import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64
from std_srvs.srv import SetBool


class ParamNode(Node):
    def __init__(self):
        super().__init__('param_node')
        self.declare_parameter('gain', 1.5, ParameterDescriptor(
            description='a gain', floating_point_range=[FloatingPointRange(from_value=-10.0, to_value=10.0)]))
        self.declare_parameter('weights', [1.0, 0.0, 1.0, 0.0])
        self.add_on_set_parameters_callback(self.check)
        self.pub = self.create_publisher(Float64, 'gain_echo', 10)
        self.create_timer(0.02, lambda: self.pub.publish(Float64(data=self.get_parameter('gain').value)))
        self.create_service(SetBool, 'toggle', self.toggle)

    def check(self, params):
        for p in params:
            if p.name == 'gain' and p.value < 0:
                return SetParametersResult(successful=False, reason='gain must be >= 0 (got %g)' % p.value)
            if p.name == 'weights' and len(p.value) != 4:
                return SetParametersResult(successful=False, reason='weights needs 4 values, got %d' % len(p.value))
        return SetParametersResult(successful=True)

    def toggle(self, request, response):
        response.success = True
        response.message = 'toggled to %s' % request.data
        return response


def main():
    rclpy.init()
    node = ParamNode()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass


if __name__ == '__main__':
    main()
