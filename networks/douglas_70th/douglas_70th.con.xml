<?xml version="1.0" encoding="UTF-8"?>
<!-- Through movements only, as in the paper. -->
<connections>
    <connection from="N2C" to="C2S"/>
    <connection from="S2C" to="C2N"/>
    <connection from="W2C" to="C2E"/>
    <connection from="E2C" to="C2W"/>
</connections>
