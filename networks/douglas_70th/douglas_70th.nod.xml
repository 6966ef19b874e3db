<?xml version="1.0" encoding="UTF-8"?>
<!-- Douglas Ave (west-east) & 70th St (north-south), Des Moines: one signalised 4-way node. -->
<nodes>
    <node id="C" x="0" y="0" type="traffic_light" tl="C"/>
    <node id="N" x="0" y="750" type="dead_end"/>
    <node id="S" x="0" y="-750" type="dead_end"/>
    <node id="W" x="-750" y="0" type="dead_end"/>
    <node id="E" x="750" y="0" type="dead_end"/>
</nodes>
